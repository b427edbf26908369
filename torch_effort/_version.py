"""The package's version, in one place: ``torch_effort.__version__``, the distribution's metadata
(``pyproject.toml`` reads it) and the records files carry."""

__version__ = "0.1.0"
