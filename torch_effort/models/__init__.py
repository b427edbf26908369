"""Built-in models: the paper's toy models, the lazy monkey, an N-link hanging chain and a cart-pole."""

from collections.abc import Mapping
from typing import Any

from torch_effort.models.cart_pole import CartPole
from torch_effort.models.chain import HangingChain
from torch_effort.models.monkey import LazyMonkey
from torch_effort.models.toys import FreeMass, SpringMasses

__all__ = ["FreeMass", "SpringMasses", "LazyMonkey", "HangingChain", "CartPole", "MODELS", "make_model", "from_record"]

MODELS = {
    "free_mass": FreeMass,
    "spring_masses": SpringMasses,
    "lazy_monkey": LazyMonkey,
    "hanging_chain": HangingChain,
    "cart_pole": CartPole,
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


def from_record(record: Mapping[str, Any]):
    """The built-in model a record describes (:meth:`~torch_effort.LagrangianModel.describe`: a dataset
    manifest's ``config.model``, a surrogate spec's ``model``): its ``class`` with its ``parameters``;
    a :class:`HangingChain` has as many links as the record's ``coordinates`` (or, without them, as
    ``mass<i>`` parameters).

    Raises:
        ValueError: a class that is not a built-in model, parameters it does not take, or
            coordinates other than the rebuilt model's.
    """
    classes = {cls.__name__: cls for cls in MODELS.values()}
    name = record.get("class")
    if name not in classes:
        raise ValueError(f"model.class: expected one of the built-in models {sorted(classes)}, got {name!r}")
    parameters = dict(record.get("parameters") or {})
    options = {}
    if classes[name] is HangingChain:
        coordinates = record.get("coordinates")
        options["n_links"] = len(coordinates) if coordinates else sum(k.startswith("mass") for k in parameters)
    try:
        model = classes[name](**options, **parameters)
    except (TypeError, ValueError) as e:
        raise ValueError(f"model.parameters: {name} does not take {record.get('parameters')!r} ({e})") from None
    coordinates = record.get("coordinates")
    if coordinates is not None and list(coordinates) != list(model.coordinates):
        raise ValueError(f"model.coordinates: the record has {list(coordinates)}, {name} has {list(model.coordinates)}")
    return model
