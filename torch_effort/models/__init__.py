"""Built-in models: the paper's toy models, the lazy monkey and an N-link hanging chain."""

from torch_effort.models.chain import HangingChain
from torch_effort.models.monkey import LazyMonkey
from torch_effort.models.toys import FreeMass, SpringMasses

__all__ = ["FreeMass", "SpringMasses", "LazyMonkey", "HangingChain", "MODELS", "make_model"]

MODELS = {
    "free_mass": FreeMass,
    "spring_masses": SpringMasses,
    "lazy_monkey": LazyMonkey,
    "hanging_chain": HangingChain,
}


def make_model(name: str, **kwargs):
    """Build a built-in model by its registry name.

    Raises:
        ValueError: if ``name`` is not one of :data:`MODELS`.
    """
    try:
        cls = MODELS[name]
    except KeyError:
        raise ValueError(f"model: unknown model {name!r}; expected one of {sorted(MODELS)}") from None
    return cls(**kwargs)
