"""The frontier-selector registry: every selection method by name, learned policy included.

It sits above both the baselines (``flightstack.exploration``) and the learned policy
(``flightstack.policy.onnx_selector``), so neither imports the other to be built by name: the
evaluator, the executive, ``replay`` and the CLI ask this module. The methods (the names the
evaluator, the executive and the CLI use) are described in ``flightstack.exploration.selectors``;
``policy`` is ``OnnxPolicySelector``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Final

from flightstack.core.errors import ConfigError
from flightstack.exploration.omniscient import OmniscientConfig, OmniscientSelector
from flightstack.exploration.reference_selectors import REFERENCE_NAMES, make_reference_selector
from flightstack.exploration.selectors import (
    FrontierSelector,
    HybridSelector,
    InformationGainSelector,
    NearestPathSelector,
    NearestSelector,
    RandomSelector,
)
from flightstack.exploration.tare import TareConfig, TareLocalSelector
from flightstack.policy.onnx_selector import OnnxPolicySelector

__all__ = ["REFERENCE_NAMES", "SELECTOR_NAMES", "make_selector"]

SELECTOR_NAMES: Final[tuple[str, ...]] = (
    "random",
    "nearest",
    "nearest_path",
    "ig",
    "hybrid25",
    "hybrid50",
    "hybrid75",
    "tare",
    "omniscient",
    "policy",
)
"""The methods ``make_selector`` builds with arguments (``REFERENCE_NAMES`` take none)."""

_FACTORIES: Final[dict[str, Callable[..., FrontierSelector]]] = {
    "random": lambda **kw: RandomSelector(**kw),
    "nearest": lambda **kw: NearestSelector(**kw),
    "nearest_path": lambda **kw: NearestPathSelector(**kw),
    "ig": lambda **kw: InformationGainSelector(**kw),
    "hybrid25": lambda **kw: HybridSelector(alpha=0.25, **kw),
    "hybrid50": lambda **kw: HybridSelector(alpha=0.5, **kw),
    "hybrid75": lambda **kw: HybridSelector(alpha=0.75, **kw),
    "tare": lambda **kw: TareLocalSelector(TareConfig(**kw)),
    "omniscient": lambda **kw: OmniscientSelector(OmniscientConfig(**kw)),
    "policy": lambda **kw: OnnxPolicySelector(**kw),
}


def make_selector(name: str, **kwargs: Any) -> FrontierSelector:
    """Build a selector by method name.

    Args:
        name: One of ``SELECTOR_NAMES`` (or ``REFERENCE_NAMES``, which take no arguments).
        **kwargs: Passed to the selector's constructor or config (e.g. ``model_path`` for
            ``policy``, ``TareConfig`` fields for ``tare``).

    Returns:
        A fresh selector.

    Raises:
        ConfigError: Unknown name or bad arguments.
        PolicyError: ``policy`` whose model cannot be loaded.
    """
    if name in REFERENCE_NAMES and not kwargs:
        return make_reference_selector(name)
    factory = _FACTORIES.get(name)
    if factory is None:
        known = ", ".join(SELECTOR_NAMES + REFERENCE_NAMES)
        raise ConfigError(f"unknown selector {name!r}; expected one of {known}")
    try:
        return factory(**kwargs)
    except TypeError as e:
        raise ConfigError(f"bad arguments for selector {name!r}: {e}") from e
