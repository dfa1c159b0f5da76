"""quadsmc: sliding-mode control of a 6-DOF quadrotor (Castillo model) with an EKF observer.

The public API:

    import quadsmc
    scenario = quadsmc.load_scenario("paper", overrides=["controller.switching=sign"])
    result = quadsmc.simulate(scenario)
    result.metrics["position_rmse_m"], result.X, result.U
    quadsmc.plot(result, "figures/")
"""

from quadsmc.params import QuadParams
from quadsmc.results import Result, write_results
from quadsmc.scenario import Scenario, ScenarioError, load_scenario, packaged_scenarios
from quadsmc.sim import build_controller, build_estimator, build_plant, build_reference, simulate


def plot(result: Result, folder: str) -> list[str]:
    """Write the figures of a Result into `folder`; returns their paths (see quadsmc.plots)."""
    from quadsmc.plots import make_figures

    return [str(p) for p in make_figures(result, folder)]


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
