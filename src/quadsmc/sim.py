"""Flights from scenarios: components built, random inputs drawn, the loop run, metrics made.

    reference -> controller -> mixer -> plant (RK4) -> sensors -> estimator -> controller

`build` turns a validated scenario into a `Flight`: the four components (quadsmc.components)
with their records, the time base and the pre-drawn inputs. `simulate` flies it on the plain
Python path: loop.py's `run_flight` bound to the components' plain functions (the engine binds
the same loop to their compiled twins). The plant is integrated by RK4 at the plant step dt;
the controller runs every `control_every` plant steps and its rotor speeds are held in between
(zero-order hold). Row n of every recorded array is the situation at t = n dt.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from quadsmc.components import (
    BuildContext,
    Built,
    build_component,
    check_controller,
    check_estimator,
    functions_of,
    plain,
)
from quadsmc.disturbances import encode_table
from quadsmc.envelope import FAIL_NONE, failure_message
from quadsmc.loop import Adapted, Inputs, Records, Timing, bind, loop_roles
from quadsmc.metrics import flight_metrics
from quadsmc.model import N_STATE
from quadsmc.noise import Draws
from quadsmc.plant import PLANTS, PlantConfig
from quadsmc.references import ReferenceConfig, Trajectory
from quadsmc.results import Result
from quadsmc.scenario import Scenario
from quadsmc.sensors import POSITION, imu_errors, measurement_errors
from quadsmc.wind import (
    DRYDEN_FACTORS,
    DRYDEN_STATES,
    dryden_factors,
    dryden_start,
    filter_series,
    wind_series,
)
from quadsmc.wind import airspeed as wind_airspeed
from quadsmc.wind import drawn_in_kernel as wind_drawn_in_kernel

ProgressFn = Callable[[int, int], None]


class DrawSpec(NamedTuple):
    """What a kernel needs to draw a flight's noise and wind itself (sim.build's
    draw_in_kernel): the seed, each measured entry's std and bias (noise = z std + bias),
    pair_noise_factors ((0, 4) without plant noise), the outliers (fraction, magnitude and the
    measured entries they move: sensors.measurement_errors; empty without), and the wind it
    makes (wind.drawn_in_kernel): its mean (3, empty without wind), the Dryden filters'
    factors (wind.dryden_factors, empty without turbulence) and their first state
    (wind.dryden_start); a part that build's `keep` keeps where the flight has none is there,
    with zeros."""

    seed: int  # first, and dryden_start last: what a seed draws (reseeder makes them so)
    sensor_std: np.ndarray
    sensor_bias: np.ndarray
    plant_factors: np.ndarray
    outliers: np.ndarray = np.zeros(0)
    outlier_columns: tuple[int, ...] = ()
    wind_mean: np.ndarray = np.zeros(0)
    dryden: np.ndarray = np.zeros(0)
    dryden_start: np.ndarray = np.zeros(0)


@dataclass(frozen=True)
class Flight:
    """Everything one flight needs, built once from a validated scenario (random draws included):
    the four components (functions and records), the nominal vehicle, the time base, the inputs."""

    controller: Built
    estimator: Built
    plant: Built
    reference: Built
    p: np.ndarray
    timing: Timing
    inputs: Inputs
    draws: DrawSpec | None = None

    @property
    def n_steps(self) -> int:
        return self.timing.n_steps

    def functions(self) -> dict[str, Callable]:
        """The component functions by the loop's role names (loop.py ROLES)."""
        c, e, pl, r = self.controller, self.estimator, self.plant, self.reference
        return {"ctrl_init": c.init, "ctrl_step": c.step, "est_init": e.init,
                "est_predict": e.predict, "est_update": e.update, "est_output": e.output,
                "plant_init": pl.init, "plant_step": pl.step, "ref_step": r.step}

    def loop_functions(self) -> dict[str, Any]:
        """The functions the loop calls, by its ROLES (loop.loop_roles): a component's that
        write into their outputs where it has them, adapters around its others."""
        c, e, pl, r = self.controller, self.estimator, self.plant, self.reference
        into = {"ctrl_work": c.into("work"), "ctrl_step": c.into("step_into"),
                "est_work": e.into("work"), "est_predict": e.into("predict_into"),
                "est_update": e.into("update_into"), "est_output_into": e.into("output_into"),
                "est_copy": e.into("copy_into"), "plant_work": pl.into("work"),
                "plant_step": pl.into("step_into"), "ref_step": r.into("step_into")}
        return loop_roles(self.functions(), into)

    def check(self, wrap: Callable[[Callable], Callable] = plain) -> None:
        """Run the controller and the estimator once and check their outputs' shapes (`wrap`:
        how to call each function; the engine compiles the user's here, to name a failure)."""
        X0 = self.inputs.X0
        # what predict takes: the believed rotor input (4), or with an IMU its mean (6) then U
        u = np.zeros(10 if self.timing.imu_every else 4)
        check_estimator(self.estimator, X0, u, self.inputs.sensor_idx.size, wrap)
        check_controller(self.controller, X0, plain(self.reference.step)(self.reference.cfg, 0.0), wrap)


def _pair_noise(draws: Draws, density: np.ndarray, h: float, n: int) -> np.ndarray:
    """n draws of the discrete white-acceleration noise (model.white_accel_covariance), by the
    closed-form Cholesky factor of each 2 x 2 block: s [[sqrt(h^3/3), 0], [sqrt(3h)/2, sqrt(h)/2]]
    on columns 2i, 2i + 1 of stream "plant" (row: the step). pair_noise_factors gives the
    factors; the batch kernel draws the same entries with the same arithmetic."""
    z = draws.normals("plant", n, 12)
    w = np.empty((n, 12))
    f = pair_noise_factors(density, h)
    for i in range(6):
        w[:, 2 * i] = f[i, 0] * z[:, 2 * i]
        w[:, 2 * i + 1] = f[i, 1] * (f[i, 2] * z[:, 2 * i] + f[i, 3] * z[:, 2 * i + 1])
    return w


def pair_noise_factors(density: np.ndarray, h: float) -> np.ndarray:
    """(6, 4): per (value, rate) pair, s a, s, b, c of _pair_noise."""
    a, b, c = math.sqrt(h**3 / 3.0), math.sqrt(3.0 * h) / 2.0, math.sqrt(h) / 2.0
    return np.array([[s * a, s, b, c] for s in map(float, density)])


def context(scenario: Scenario, x0_hat: np.ndarray) -> BuildContext:
    """What components' records may read besides their own section."""
    sim, sens = scenario.simulation, scenario.sensors
    return BuildContext(scenario.vehicle.vector(), sim.dt, sim.dt * sim.control_every,
                        sim.dt * sens.sample_every, sens.indices, x0_hat, scenario,
                        scenario.plant.kind, sim.dt * sim.estimator_period,
                        sim.position_period // sim.control_every)


def initial_state(scenario: Scenario) -> np.ndarray:
    """X(0) in the eq. 12 order from the scenario's [initial] section."""
    ini = scenario.initial
    X0 = np.zeros(N_STATE)
    X0[0:6:2], X0[1:6:2] = ini.position, ini.velocity
    X0[6:12:2], X0[7:12:2] = ini.attitude, ini.rates
    return X0


def build_controller(scenario: Scenario, x0_hat: np.ndarray | None = None) -> Built:
    """The scenario's controller, ready to fly: `c.init(c.cfg, X_hat)`, `c.step(c.cfg, ...)`."""
    x0 = initial_state(scenario) if x0_hat is None else x0_hat
    return build_component("controller", scenario.controller, context(scenario, x0))


def build_estimator(scenario: Scenario, x0_hat: np.ndarray | None = None) -> Built:
    """The scenario's estimator, ready to fly (x0_hat: its first estimate; by default X(0) +
    estimator.initial_offset, without the sampled initial error)."""
    x0 = initial_state(scenario) + np.array(scenario.estimator.initial_offset) \
        if x0_hat is None else x0_hat
    return build_component("estimator", scenario.estimator, context(scenario, x0))


def build_plant(scenario: Scenario) -> Built:
    """The scenario's true plant: `s = pl.init(pl.cfg, X, w)`, `pl.step(pl.cfg, s, w, t, wind, dt)`."""
    cfg = PlantConfig(scenario.plant.vector(scenario.vehicle), encode_table(scenario.disturbances))
    kind = scenario.plant.kind
    plant = PLANTS[kind]
    fns = {name: getattr(plant, name) for name in ("init", "step", "work", "step_into")
           if hasattr(plant, name)}
    return Built(kind, fns, cfg)


def build_reference(scenario: Scenario) -> Built:
    """The scenario's reference: `r.step(r.cfg, t)` -> (4, 5)."""
    pk, pp = scenario.reference.position.encode()
    yk, yp = scenario.reference.yaw.encode()
    return Built("trajectory", {"step": Trajectory.step, "step_into": Trajectory.step_into},
                 ReferenceConfig(pk, pp, yk, yp))


# What a kernel drawing a flight's noise can be asked to draw even where the flight has none
# (build's `keep`): outliers at fraction 0 (the hit test never passes), wind of zero mean and
# zero turbulence (its filters' factors and first state zero: the wind is +0.0 at every step,
# and v - (+0.0) is v). The numbers are the same to the bit; the kernel's structure is that
# of the flights with them, so that a study sweeping a factor from 0 compiles one kernel.
KEEPABLE = frozenset({"outliers", "wind"})


def build(scenario: Scenario, kernels: Any = None, controller: Any = None,
          estimator: Any = None, draw_in_kernel: bool = False,
          keep: frozenset[str] = frozenset()) -> Flight:
    """Build a flight from a scenario: components, inputs and every random draw.

    Every draw is quadsmc.noise's counter-based generator keyed by simulation.seed, one stream
    per use (sensor noise, plant noise, the initial estimation error, turbulence, sensor
    faults, the IMU's errors: noise.STREAMS), so changing one setting does not reshuffle the
    others and a flight draws the same numbers alone or in any batch. `kernels`: the engine's
    compiled twins (its `filter_series` and noise fillers; the numbers are the same without
    them). `controller` / `estimator` replace the scenario's with your own component classes
    (or Built components). draw_in_kernel: leave the sensor and plant noise undrawn (empty
    arrays; Inputs.draws says what they are), for a kernel that draws them itself; `keep`
    (of KEEPABLE, with draw_in_kernel) the parts of its draws it keeps where the flight has none.
    """
    if not keep <= KEEPABLE:
        raise ValueError(f"keep: {', '.join(sorted(keep - KEEPABLE))} is not one of "
                         f"{', '.join(sorted(KEEPABLE))}")
    sim = scenario.simulation
    X0 = initial_state(scenario)
    n_steps = scenario.n_steps
    draws = Draws(sim.seed, *((kernels.fill_normals, kernels.fill_uniforms) if kernels else ()))
    sens = scenario.sensors
    n_samples = -(-n_steps // sens.sample_every)
    sensor_noise = (np.zeros((0, sens.indices.size)) if draw_in_kernel
                    else measurement_errors(sens, n_samples, draws))
    wind_in_kernel = draw_in_kernel and wind_drawn_in_kernel(scenario.wind)
    wind = (wind_series(scenario.wind, n_steps, sim.dt, draws,
                        kernels.filter_series if kernels else filter_series)
            if scenario.wind.active and not wind_in_kernel else np.zeros((0, 3)))
    density = np.array(scenario.plant_noise.accel_noise_density)
    plant_noise = (np.zeros((0, N_STATE)) if draw_in_kernel or not density.any()
                   else _pair_noise(draws, density, sim.dt, n_steps))
    est = scenario.estimator
    x0_hat = X0 + np.array(est.initial_offset)
    if est.sample_initial_error:
        x0_hat = x0_hat + draws.normals("initial", 1, N_STATE)[0] * np.array(est.p0_std)
    ctx = context(scenario, x0_hat)
    ctrl = _user_component("controller", controller, scenario.controller, ctx) \
        or build_component("controller", scenario.controller, ctx)
    estm = _user_component("estimator", estimator, scenario.estimator, ctx) \
        or build_component("estimator", scenario.estimator, ctx)
    ee = sim.estimator_period
    imu = sens.imu
    imu_every = imu.every if imu.enabled else 0
    delays = sens.entry_delays() // ee  # estimator steps, per measured entry
    imu_noise = (imu_errors(imu, n_steps // imu.every, sim.dt * imu.every, draws)
                 if imu.enabled else np.zeros((0, 6)))
    timing = Timing(sim.dt, sim.control_every, sens.sample_every, n_steps, sim.envelope_tilt,
                    sim.envelope_error, int(delays.max()), sens.compensate_delay, ee, imu_every,
                    scenario.metrics.nees)
    inputs = Inputs(X0, sens.indices, sensor_noise, plant_noise, wind, imu_noise, delays)
    spec = _draw_spec(scenario, draws, wind_in_kernel, keep) if draw_in_kernel else None
    return Flight(ctrl, estm, build_plant(scenario), build_reference(scenario), ctx.p, timing,
                  inputs, spec)


def reseeded(flight: Flight, scenario: Scenario, kernels: Any = None) -> Flight | None:
    """`build(scenario, kernels, draw_in_kernel=True)`, made from `flight`: the flight built so
    from a scenario that differs from this one in simulation.seed alone, whose components are
    not built from draws (engine/batch.py's like_base). When the seed draws nothing but what
    the kernel draws itself, the components, first state and inputs are flight's and only the
    draw spec is this seed's; None when it draws more (a wind series, the IMU's errors, a
    sampled initial error, noise the kernel does not draw): build it. (`reseeder`, for one
    seed.)"""
    make = reseeder(flight, scenario, kernels)
    return None if make is None else make(scenario.simulation.seed)


def reseeder(flight: Flight, scenario: Scenario, kernels: Any = None
             ) -> Callable[[int], Flight] | None:
    """seed -> `reseeded(flight, scenario with that seed, kernels)`, or None where that is None:
    a seed sweep's flights made from its first without a scenario each (a seed sweep's build,
    0.14 ms a flight, is then a microsecond or two)."""
    wind = scenario.wind
    if (flight.draws is None or not draws_in_kernel(scenario) or scenario.sensors.imu.enabled
            or scenario.estimator.sample_initial_error
            or (wind.active and not wind_drawn_in_kernel(wind))):
        return None
    fills = (kernels.fill_normals, kernels.fill_uniforms) if kernels else ()
    spec, dt = flight.draws, scenario.simulation.dt
    same = flight.__dict__
    middle = tuple(spec)[1:-1]  # what the seed does not draw: DrawSpec's fields but its first and last

    def flight_of(seed: int) -> Flight:
        start = _dryden_first(spec, wind, dt, Draws(seed, *fills))
        made = object.__new__(Flight)  # `replace` runs the frozen dataclass's __init__: 3 us
        made.__dict__.update(same)
        made.__dict__["draws"] = DrawSpec(seed, *middle, start)
        return made

    return flight_of


def _draw_spec(scenario: Scenario, draws: Draws, wind_in_kernel: bool,
               keep: frozenset[str] = frozenset()) -> DrawSpec:
    sim, sens, wind = scenario.simulation, scenario.sensors, scenario.wind
    density = np.array(scenario.plant_noise.accel_noise_density)
    fl = sens.faults
    columns = tuple(j for j, i in enumerate(sens.indices.tolist()) if i in POSITION)
    outliers = (fl.outlier_fraction > 0.0 or "outliers" in keep) and bool(columns)
    # a kept wind where the flight has none, or no turbulence: zero mean, zero filters
    kept_wind = "wind" in keep and (wind_in_kernel or not wind.active)
    turbulence = wind_in_kernel and wind.dryden.enabled
    mean = np.asarray(wind.mean, dtype=float) if wind_in_kernel else np.zeros(3 if kept_wind else 0)
    spec = DrawSpec(
        sim.seed, sens.std(), np.asarray(fl.bias, dtype=float)[sens.indices],
        pair_noise_factors(density, sim.dt) if density.any() else np.zeros((0, 4)),
        np.array([fl.outlier_fraction, fl.outlier_magnitude]) if outliers else np.zeros(0),
        columns if outliers else (), mean,
        dryden_factors(wind.dryden, wind_airspeed(wind), sim.dt) if turbulence
        else np.zeros(DRYDEN_FACTORS if kept_wind else 0))
    return _seeded_spec(spec, scenario, draws)


def _seeded_spec(spec: DrawSpec, scenario: Scenario, draws: Draws) -> DrawSpec:
    """spec with what its seed draws: the seed, and the turbulence's first state (with
    turbulence, zero for a kept one; the rest of a draw spec is the scenario's)."""
    start = _dryden_first(spec, scenario.wind, scenario.simulation.dt, draws)
    return spec._replace(seed=scenario.simulation.seed, dryden_start=start)


def _dryden_first(spec: DrawSpec, wind: Any, dt: float, draws: Draws) -> np.ndarray:
    """The turbulence's first state that `draws` give a flight of this draw spec (zeros for a
    kept turbulence, empty without one)."""
    if spec.dryden.size and wind_drawn_in_kernel(wind) and wind.dryden.enabled:
        return dryden_start(wind.dryden, wind_airspeed(wind), dt, draws)
    return np.zeros(DRYDEN_STATES if spec.dryden.size else 0)


def draws_in_kernel(scenario: Scenario) -> bool:
    """Whether a kernel can draw this flight's sensor noise itself: Gaussian noise, bias and
    outliers (no dropouts, every sample present). Its wind too, unless it has gusts."""
    fl = scenario.sensors.faults
    return fl.dropout_fraction == 0.0 and fl.position_every == 1


def _user_component(group: str, given: Any, spec: Any, ctx: BuildContext) -> Built | None:
    """A component passed in code: a Built one as it is, or a class / module with the
    group's functions (its record made from the scenario's section when it has `record`)."""
    if given is None or isinstance(given, Built):
        return given
    fns = functions_of(group, given, f"{group} {given!r}")
    record = getattr(given, "record", None)
    cfg = record(spec, ctx) if record is not None else ()
    kind = getattr(given, "__name__", type(given).__name__)
    return Built(kind, fns, cfg)


def new_records(N: int, ny: int, dt: float) -> dict[str, np.ndarray]:
    """The recorded arrays of a flight of N plant steps with ny measured entries."""
    return {
        "t": np.arange(N) * dt,
        "X": np.empty((N, N_STATE)),
        "X_hat": np.empty((N, N_STATE)),
        "reference": np.empty((N, N_STATE)),
        "U_cmd": np.empty((N, 4)),
        "U": np.empty((N, 4)),
        "rotor_speeds": np.empty((N, 4)),
        "S": np.empty((N, 6)),
        "disturbance": np.empty((N, 6)),
        "saturated": np.zeros(N, dtype=bool),
        "limited": np.zeros(N, dtype=bool),
        "y": np.full((N, ny), np.nan),
        "innovation": np.full((N, ny), np.nan),
        "nis": np.full(N, np.nan),
        "rejected": np.zeros(N, dtype=bool),
        "P_diag": np.full((N, N_STATE), np.nan),
        "nees": np.full(N, np.nan),
        "d_hat": np.full((N, 6), np.nan),
        "imu": np.full((N, 6), np.nan),
    }


def run(flight: Flight, loop: Callable, tick: Callable[[int], None] | None = None
        ) -> tuple[dict[str, np.ndarray], tuple[str, float] | None]:
    """Fly `flight` on a bound loop (loop.py); returns the records of the rows flown and
    the failure (reason, time) or None."""
    tm = flight.timing
    rec = new_records(tm.n_steps, flight.inputs.sensor_idx.size, tm.dt)
    status = np.zeros(2, dtype=np.int64)
    error = None
    try:
        loop(flight.controller.cfg, flight.estimator.cfg, flight.plant.cfg, flight.reference.cfg,
             flight.p, tm, flight.inputs, Records(**rec), status, tick)
    except (np.linalg.LinAlgError, FloatingPointError, ValueError, ZeroDivisionError) as exc:
        error = f"{type(exc).__name__}: {exc}"
    rows, code = int(status[0]), int(status[1])
    failure = None
    if error is not None:
        failure = (error, rows * tm.dt)
    elif code != FAIL_NONE:
        failure = (failure_message(code, tm.envelope_tilt, tm.envelope_error), rows * tm.dt)
    if failure is not None:  # keep the rows flown: row `rows` was not reached
        rec = {k: v[:max(rows, 1)] for k, v in rec.items()}
    return rec, failure


def finish(scenario: Scenario, flight: Flight, rec: dict[str, np.ndarray],
           failure: tuple[str, float] | None) -> Result:
    """The Result of a flight: its records and metrics."""
    tm = flight.timing
    metrics = flight_metrics(rec, scenario.metrics.settle_time, tm.dt * tm.control_every)
    metrics["failed"] = failure is not None
    metrics["failure_reason"] = failure[0] if failure else None
    metrics["failure_time_s"] = failure[1] if failure else None
    return Result(scenario=scenario, arrays=rec, metrics=metrics)


def python_loop(flight: Flight) -> Callable:
    """loop.py's `run_flight` bound to the flight's components' plain functions."""
    return bind({k: v if isinstance(v, Adapted) else plain(v)
                 for k, v in flight.loop_functions().items()})


def simulate(scenario: Scenario, progress: ProgressFn | None = None, controller: Any = None,
             estimator: Any = None) -> Result:
    """Fly the scenario on the plain-Python path and return its Result (arrays and metrics).

    The loop is loop.py's `run_flight` with the components' plain functions: the
    readable reference the compiled engine is tested against. `controller` / `estimator`
    replace the scenario's with your own components (see quadsmc.components for the contract).
    """
    flight = build(scenario, controller=controller, estimator=estimator)
    flight.check()
    loop = python_loop(flight)
    N = flight.n_steps
    last = [time.perf_counter()]

    def tick(n: int) -> None:
        now = time.perf_counter()
        if now - last[0] > 0.1:
            progress(n, N)  # type: ignore[misc]
            last[0] = now

    # a diverging flight overflows before the envelope check that ends it sees the inf: the
    # engine computes the same IEEE values silently, and the failure is reported either way
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        rec, failure = run(flight, loop, tick if progress is not None else None)
    if progress is not None:
        progress(N, N)
    return finish(scenario, flight, rec, failure)
