"""The generic compiled loop takes no heap block a step (numba's NRT allocation statistics).

What the loop and the components write into is made once per flight (loop.py ROLES); the
blocks a flight takes are counted for a flight of 1 s and one of 2 s, so that what it takes
once (its state, its scratch, its records' views) cancels and what is left is per step.
"""

import numba
import numpy as np
import pytest
from numba.core.runtime import _nrt_python, rtsys

import quadsmc
from quadsmc.components import ComponentError
from quadsmc.control.smc import SMC
from quadsmc.engine.fill import kernels as engine_kernels
from quadsmc.engine.single import fly_records
from quadsmc.sim import build

pytestmark = pytest.mark.slow  # compiles the generic loop


def _blocks() -> int:
    return rtsys.get_allocation_stats().alloc


def blocks_per_step(name: str, sets: list[str], **components) -> float:
    _nrt_python.memsys_enable_stats()
    taken = []
    for seconds in (1.0, 2.0):
        sc = quadsmc.load_scenario(name, [f"simulation.duration={seconds}", "metrics.settle_time=0",
                                          *sets])
        flight = build(sc, engine_kernels(), **components)
        rec, failure, tier, _ = fly_records(flight, "generic")  # compiled outside the count
        assert tier == "generic" and failure is None
        before = _blocks()
        fly_records(flight, "generic")
        taken.append((_blocks() - before, flight.timing.n_steps))
    (a, na), (b, nb) = taken
    return (b - a) / (nb - na)


def test_the_statistics_count_what_a_compiled_function_takes():
    @numba.njit
    def takes(n):
        s = 0.0
        for i in range(n):
            s += np.ones(3)[0] + i
        return s

    _nrt_python.memsys_enable_stats()
    takes(1)
    before = _blocks()
    takes(50)
    assert _blocks() - before == 50  # one array a call: what the loop's test would see


@pytest.mark.parametrize("sets", [
    [],                                                            # the paper's flight
    ["estimator.estimate_disturbances=true"],                      # 18 states, d_hat to the SMC
    ["estimator.gate_probability=0.9"],                            # gated, some samples rejected
    ["sensors.faults.dropout_fraction=0.3"],                       # missing entries: the gather
    ["sensors.delay=5"],                                           # fused late, propagated
    ["sensors.delay=10", "sensors.position_delay=20"],             # entries of different delays
    ["simulation.control_every=2", "sensors.sample_every=6",       # multirate, mean input,
     "simulation.estimator_every=3", "simulation.position_loop_every=2"],  # a latched position loop
    ["plant_noise.accel_noise_density=[0.1, 0.1, 0.1, 0.1, 0.1, 0.1]", "controller.switching='tanh'",
     "disturbances=[{kind='sinusoid', force=[0.1, 0, 0]}, {kind='step', start=0.5, torque=[0, 0.01, 0]}]"],
], ids=["paper", "disturbance-states", "gated", "dropouts", "delayed", "mixed-delays", "multirate",
        "noise-disturbances"])
def test_generic_loop_takes_no_heap_block_a_step(sets):
    assert blocks_per_step("paper", sets) == 0.0


@pytest.mark.parametrize("name, sets", [
    ("robust_rigid", ["estimator={kind='ukf'}"]),
    ("paper", ["controller={kind='se3'}", "estimator={kind='ukf'}",
               "sensors.faults.dropout_fraction=0.2"]),
    ("paper", ["controller={kind='pid'}", "estimator={kind='luenberger'}", "sensors.delay=5"]),
    ("paper", ["sensors.imu.enabled=true", "estimator={kind='ins', estimate_disturbances=true}"]),
], ids=["rigid-body-ukf", "se3-ukf-dropouts", "pid-luenberger-delayed", "ins-imu-disturbance"])
def test_the_other_built_in_components_take_none_either(name, sets):
    # every built-in set: python benchmarks/allocations.py (each compiles its own loop)
    assert blocks_per_step(name, sets) == 0.0


class MySMC:
    """A user's controller written as the allocation-free protocol asks: the SMC's functions
    under the user's own class (what a research variant starts from)."""

    Config = SMC.Config
    record = staticmethod(SMC.record)
    init = staticmethod(SMC.init)
    step = staticmethod(SMC.step)
    work = staticmethod(SMC.work)
    step_into = staticmethod(SMC.step_into)


class HalfWay:
    Config = SMC.Config
    record = staticmethod(SMC.record)
    init = staticmethod(SMC.init)
    step = staticmethod(SMC.step)
    step_into = staticmethod(SMC.step_into)  # without `work`


def _short_step_into(cfg, z, t, X_hat, ref, d_hat, zn, U, S, att):  # no `work`
    return zn, False


class ShortStep(MySMC):
    step_into = staticmethod(_short_step_into)


def test_a_component_defines_all_of_its_into_functions_or_none():
    sc = quadsmc.load_scenario("paper", ["simulation.duration=0.1", "metrics.settle_time=0"])
    with pytest.raises(ComponentError, match="defines step_into but not work"):
        build(sc, controller=HalfWay)
    with pytest.raises(ComponentError, match=r"step_into must take 11 arguments \(cfg, z, t, X_hat"):
        build(sc, controller=ShortStep)  # named at the edge, not by numba's typing
    flight = build(sc, controller=MySMC)
    assert flight.loop_functions()["ctrl_step"] is SMC.step_into
    del MySMC.work, MySMC.step_into  # a value-returning one: adapted
    try:
        roles = build(sc, controller=MySMC).loop_functions()
        assert roles["ctrl_step"].value is SMC.step and roles["ctrl_work"].value is None
    finally:
        MySMC.work, MySMC.step_into = staticmethod(SMC.work), staticmethod(SMC.step_into)
