"""quadsmc: sliding-mode control of a 6-DOF quadrotor (Castillo model) with an EKF observer.

The public API:

    import quadsmc
    scenario = quadsmc.load_scenario("paper", overrides=["controller.switching=sign"])
    result = quadsmc.simulate(scenario)
    result.metrics["position_rmse_m"], result.X, result.U
    quadsmc.plot(result, "figures/")
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

# Public names resolve on first use (PEP 562), so that `import quadsmc` and `quadsmc --help`
# do not pay for scipy, pydantic's models and numba before anything asks for them.
_LAZY = {
    "QuadParams": "quadsmc.params",
    "Result": "quadsmc.results",
    "write_results": "quadsmc.results",
    "Scenario": "quadsmc.scenario",
    "ScenarioError": "quadsmc.scenario",
    "load_scenario": "quadsmc.scenario",
    "packaged_scenarios": "quadsmc.scenario",
    "build_controller": "quadsmc.sim",
    "build_estimator": "quadsmc.sim",
    "build_plant": "quadsmc.sim",
    "build_reference": "quadsmc.sim",
    "simulate": "quadsmc.sim",
}

if TYPE_CHECKING:
    from quadsmc.params import QuadParams
    from quadsmc.results import Result, write_results
    from quadsmc.scenario import Scenario, ScenarioError, load_scenario, packaged_scenarios
    from quadsmc.sim import build_controller, build_estimator, build_plant, build_reference, simulate


def __getattr__(name: str) -> Any:
    mod = _LAZY.get(name)
    if mod is None:
        raise AttributeError(f"module 'quadsmc' has no attribute {name!r}")
    value = getattr(import_module(mod), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_LAZY])


def plot(result: Result, folder: str, formats: tuple[str, ...] = ("png",)) -> list[str]:
    """Write the figures of a Result into `folder` (png, pdf, svg); returns their paths (see
    quadsmc.plots)."""
    from quadsmc.plots import make_figures

    return [str(p) for p in make_figures(result, folder, tuple(formats))]


__all__ = [
    "QuadParams",
    "Result",
    "Scenario",
    "ScenarioError",
    "build_controller",
    "build_estimator",
    "build_plant",
    "build_reference",
    "load_scenario",
    "packaged_scenarios",
    "plot",
    "simulate",
    "write_results",
]
__version__ = "0.1.0"
