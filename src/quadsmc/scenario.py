"""The scenario: one typed, validated, immutable description of a flight.

Scenarios are TOML files. Every field has a default, a unit and a range (see each Field's
description); unknown keys are errors. `load_scenario` reads a file (or a packaged scenario by
name), applies `--set key=value` overrides and validates once; everything downstream trusts
the result. Errors are raised as `ScenarioError` with one line naming the field.
"""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path
from typing import Any, NamedTuple

import tomli_w
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    SerializeAsAny,
    ValidationError,
    field_validator,
    model_validator,
)

from quadsmc.components import ComponentError, ComponentSpec, spec_model
from quadsmc.control.smc import SMCSpec
from quadsmc.disturbances import Disturbance, Gust
from quadsmc.estimation.quadrotor import EstimatorBase, EstimatorSpec
from quadsmc.params import QuadParams
from quadsmc.plant import PlantSpec
from quadsmc.references import Helix, PositionReference, YawRamp, YawReference
from quadsmc.sensors import Sensors
from quadsmc.wind import Wind

Vec3 = tuple[float, float, float]
PACKAGED = "quadsmc.scenarios"


# What one flight's records and their writing take per plant step: about 110 recorded floats,
# the generated tier's packed covariance for the NEES (78 floats), and a copy while writing.
RECORD_BYTES_PER_STEP = 1500
MAX_TEXT = 1_000_000       # a scenario file or --set value [characters]
MAX_DEPTH = 12             # tables and arrays nested
MAX_ITEMS = 10_000         # entries of one array, keys of one table


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation (Linux /proc/meminfo), None if unknown."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def check_shape(value: Any, where: str, depth: int = 0) -> None:
    """Refuse input too deeply nested or too long before anything walks it recursively."""
    if depth > MAX_DEPTH:
        raise ScenarioError(f"{where}: nested more than {MAX_DEPTH} levels deep")
    if isinstance(value, dict | list):
        if len(value) > MAX_ITEMS:
            raise ScenarioError(f"{where}: {len(value)} entries, at most {MAX_ITEMS} allowed")
        for k, v in (value.items() if isinstance(value, dict) else enumerate(value)):
            if isinstance(k, str) and len(k) > 200:
                raise ScenarioError(f"{where}: a key of {len(k)} characters (at most 200)")
            check_shape(v, f"{where}.{k}" if where else str(k), depth + 1)
    elif isinstance(value, str) and len(value) > MAX_TEXT // 10:
        raise ScenarioError(f"{where}: a string of {len(value)} characters, at most "
                            f"{MAX_TEXT // 10} allowed")


class ScenarioError(ValueError):
    """A scenario could not be read or validated; the message is one line naming the field
    (`loc`: the field's path, when validation found it)."""

    def __init__(self, message: str, loc: tuple[Any, ...] = ()) -> None:
        super().__init__(message)
        self.loc = loc


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False,
                              populate_by_name=True)


class Simulation(_Section):
    duration: float = Field(20.0, gt=0.0, le=36000.0, description="flight length [s]")
    dt: float = Field(1e-3, gt=0.0, le=0.1, description="plant (RK4) step [s]")
    control_every: int = Field(1, ge=1, le=1000,
                               description="controller (attitude loop) period in plant steps "
                               "(zero-order hold of the rotor commands)")
    position_loop_every: int | None = Field(
        None, ge=1, le=100000,
        description="position loop period in plant steps, a multiple of control_every: its thrust "
        "and tilt commands are held in between (default: control_every, one rate)")
    estimator_every: int | None = Field(
        None, ge=1, le=100000,
        description="estimator period in plant steps: it predicts over the mean input since its "
        "last step; sensors.sample_every and sensors.delay are multiples of it (default: "
        "control_every)")
    seed: int = Field(0, ge=0, le=2**63 - 1, description="seed of every random draw")
    envelope_tilt: float = Field(1.3, gt=0.0, lt=1.57,
                                 description="a flight whose |theta| or |phi| exceeds this fails [rad]")
    envelope_error: float = Field(50.0, gt=0.0,
                                  description="a flight farther than this from its reference fails [m]")

    @property
    def position_period(self) -> int:
        """The position loop's period in plant steps."""
        return self.control_every if self.position_loop_every is None else self.position_loop_every

    @property
    def estimator_period(self) -> int:
        """The estimator's period in plant steps."""
        return self.control_every if self.estimator_every is None else self.estimator_every


class Initial(_Section):
    position: Vec3 = Field((1.0, 0.0, 0.0), description="(x, y, z) [m]")
    velocity: Vec3 = Field((0.0, 0.0, 0.0), description="(xd, yd, zd) [m/s]")
    attitude: Vec3 = Field((0.0, 0.0, 0.0), description="(psi, theta, phi) [rad], |.| < 1.5")
    rates: Vec3 = Field((0.0, 0.0, 0.0), description="(psid, thetad, phid) [rad/s]")

    @model_validator(mode="after")
    def _tilt(self) -> Initial:
        if max(abs(self.attitude[1]), abs(self.attitude[2])) >= 1.5:
            raise ValueError("attitude: pitch and roll must lie in (-1.5, 1.5) rad")
        return self


def _component_section(group: str, value: Any, default_kind: str, base: type) -> Any:
    """Validate a [controller] / [estimator] section by the Config of the kind it names."""
    if isinstance(value, base):
        return value
    if not isinstance(value, dict):
        raise ValueError("must be a table")
    kind = value.get("kind", default_kind)
    if not isinstance(kind, str):
        raise ValueError(f"{group}.kind: must be a string (got {short(kind)})")
    if len(kind) > 300:
        raise ValueError(f"{group}.kind: a kind of {len(kind)} characters (at most 300)")
    try:
        model = spec_model(group, kind, base)
    except ComponentError as exc:
        raise ValueError(str(exc)) from None  # names the field itself: "<group>.kind: ..."
    shown = sorted(f.alias or name for name, f in model.model_fields.items() if name != "kind")
    names = {n for name, f in model.model_fields.items() for n in (name, f.alias) if n}
    unknown = [k for k in value if k not in names]
    if unknown:
        hint = (f"; to change the kind, set the whole section, e.g. --set \"{group}={{kind='{kind}'}}\""
                if kind != default_kind else "")
        raise ValueError(f"{group}.{unknown[0]}: unknown field of kind {kind!r}"
                         f"{did_you_mean(unknown[0], shown)} (its fields: {', '.join(shown)}{hint})")
    return model.model_validate({**value, "kind": kind})


class Reference(_Section):
    position: PositionReference = Field(default_factory=Helix, description="x, y, z generator (kind = ...)")
    yaw: YawReference = Field(default_factory=YawRamp, description="yaw generator (kind = ...)")


class PlantNoise(_Section):
    accel_noise_density: tuple[float, float, float, float, float, float] = Field(
        (0.0,) * 6, description="white acceleration injected into the plant per axis x, y, z, psi, "
        "theta, phi [m/s^2/sqrt(Hz), rad/s^2/sqrt(Hz)] (0: none)")

    @model_validator(mode="after")
    def _nonneg(self) -> PlantNoise:
        if any(v < 0.0 for v in self.accel_noise_density):
            raise ValueError("accel_noise_density: must be >= 0")
        return self


class Metrics(_Section):
    settle_time: float = Field(2.0, ge=0.0, description="metrics skip the first settle_time [s]")
    nees: bool = Field(
        True, description="compute the NEES (e^T P^-1 e, the filter's consistency) at each "
        "estimator step; false leaves it out, with nees_mean and the divergence test on it "
        "(None), and the factorisation of P that computes it: a covariance that stops being "
        "positive-definite then fails a flight only through its consequences (non-finite "
        "numbers, the envelope). The robustness studies, which report neither, fly so")


class Scenario(_Section):
    name: str = Field("unnamed", max_length=200, description="scenario name")
    description: str = Field("", max_length=10000, description="what this scenario shows")
    simulation: Simulation = Field(default_factory=Simulation, description="time base and seed")
    vehicle: QuadParams = Field(default_factory=QuadParams,
                                description="physical parameters (defaults: the paper preset)")
    initial: Initial = Field(default_factory=Initial, description="initial state (eq. 12)")
    reference: Reference = Field(default_factory=Reference, description="x, y, z and yaw references")
    controller: SerializeAsAny[ComponentSpec] = Field(
        default_factory=SMCSpec, description="the controller (kind = smc by default, the paper's)")
    disturbances: list[Disturbance] = Field(
        default_factory=lambda: [Gust(force=(0.3, -0.2, 0.1))], max_length=100,
        description="additive external forces and torques, summed (at most 100: each is "
        "evaluated at every step)")
    sensors: Sensors = Field(default_factory=Sensors, description="what is measured, how noisily, how often")
    estimator: SerializeAsAny[EstimatorBase] = Field(
        default_factory=EstimatorSpec,
        description="where the controller's X_hat comes from (kind = ekf by default, the paper's)")
    plant_noise: PlantNoise = Field(default_factory=PlantNoise,
                                    description="process noise injected into the true plant")
    plant: PlantSpec = Field(default_factory=PlantSpec,
                             description="the true plant and its parameter errors")
    wind: Wind = Field(default_factory=Wind, description="mean wind, gusts and Dryden turbulence")
    metrics: Metrics = Field(default_factory=Metrics, description="how metrics are computed")

    @field_validator("controller", mode="before")
    @classmethod
    def _controller(cls, v: Any) -> Any:
        return _component_section("controller", v, "smc", ComponentSpec)

    @field_validator("estimator", mode="before")
    @classmethod
    def _estimator(cls, v: Any) -> Any:
        return _component_section("estimator", v, "ekf", EstimatorBase)

    @model_validator(mode="after")
    def _consistency(self) -> Scenario:
        sim = self.simulation
        steps = sim.duration / sim.dt
        if steps > 5e7:
            raise ValueError("simulation: duration / dt must be at most 5e7 steps")
        if steps < 2:
            raise ValueError(f"simulation: duration / dt must be at least 2 steps (got {steps:.3g})")
        if self.metrics.settle_time > sim.duration - sim.dt:
            raise ValueError("metrics.settle_time: must end at least one step (simulation.dt) "
                             "before simulation.duration, or no sample is left to measure")
        need = 2 * RECORD_BYTES_PER_STEP * (steps + 1)
        have = available_memory()
        if have is not None and need > have / 2:
            raise ValueError(f"simulation: duration / dt = {steps:.3g} steps would record "
                             f"{need / 2**30:.1f} GiB, more than half of the {have / 2**30:.1f} "
                             "GiB this machine has available; fly shorter or with a larger "
                             "simulation.dt")
        if sim.position_period % sim.control_every:
            raise ValueError("simulation.position_loop_every: must be a multiple of "
                             "simulation.control_every (the position loop runs at control steps)")
        rate = ("simulation.estimator_every" if sim.estimator_every is not None
                else "simulation.control_every (the estimator's period unless "
                "simulation.estimator_every is set)")
        if self.sensors.sample_every % sim.estimator_period:
            raise ValueError(f"sensors.sample_every: must be a multiple of {rate}")
        if self.sensors.delay % sim.estimator_period:
            raise ValueError(f"sensors.delay: must be a multiple of {rate}")
        pd = self.sensors.position_delay
        if pd is not None and pd % sim.estimator_period:
            raise ValueError(f"sensors.position_delay: must be a multiple of {rate}")
        if pd is not None and pd != self.sensors.delay and not self.sensors.compensate_delay:
            raise ValueError("sensors.position_delay: the naive filter (sensors.compensate_delay = "
                             "false) takes one delay for the whole sample; set it equal to "
                             "sensors.delay, or compensate")
        imu = self.sensors.imu
        if imu.enabled and sim.estimator_period % imu.every:
            ee = sim.estimator_period
            raise ValueError(f"sensors.imu.every: the estimator's period ({ee} plant step"
                             f"{'s' * (ee != 1)}, simulation.estimator_every) must be a whole "
                             "number of IMU periods")
        takes_imu = self.estimator.predicts_with_imu
        if takes_imu and not imu.enabled:
            raise ValueError(f"estimator.kind: {self.estimator.kind} predicts with the IMU; set "
                             "sensors.imu.enabled = true")
        if self.estimator.kind == "ins" and self.sensors.measured == "full":
            raise ValueError("estimator.kind: ins fuses positions and angles; sensors.measured = "
                             "'full' measures angle rates, which are not its states (pose or position)")
        # the oracle and finite differences ignore what predict is given
        if imu.enabled and not takes_imu and self.estimator.kind not in ("true_state",
                                                                         "finite_difference"):
            raise ValueError(f"sensors.imu.enabled: the {self.estimator.kind} estimator predicts "
                             "with the rotor inputs, not the IMU (estimator.kind = 'ins' does; "
                             "a section whose predicts_with_imu is true)")
        if self.estimator.kind == "finite_difference" and self.sensors.measured == "position":
            raise ValueError("estimator.kind: finite_difference needs sensors.measured = pose or full")
        return self

    @property
    def n_steps(self) -> int:
        return int(round(self.simulation.duration / self.simulation.dt))

    def to_dict(self) -> dict[str, Any]:
        """Plain data (TOML-ready: infinities are written as TOML inf)."""
        return self.model_dump(mode="python", by_alias=True)

    def to_toml(self) -> str:
        """The resolved scenario as TOML; `load_scenario` reads it back to an equal Scenario."""
        return tomli_w.dumps(_tomlable(self.to_dict()))


def _lists(v: Any) -> Any:
    """A deep copy with tuples as lists, so that any element can be set."""
    if isinstance(v, dict):
        return {k: _lists(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_lists(x) for x in v]
    return v


def _tomlable(v: Any) -> Any:
    # TOML has no null: a None field is left out, which reads back as its default (None).
    if isinstance(v, dict):
        return {k: _tomlable(x) for k, x in v.items() if x is not None}
    if isinstance(v, list | tuple):
        return [_tomlable(x) for x in v]
    return v


def did_you_mean(word: str, choices: Any) -> str:
    """' (did you mean 'x'?)' for the closest of `choices`, or '' when none is close."""
    import difflib

    close = difflib.get_close_matches(str(word), [str(c) for c in choices], n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _pick(annotation: Any, node: Any) -> Any:
    """The model class a value of `annotation` takes for the data `node` (a discriminated
    union picks by the node's kind), or None."""
    import typing

    args = typing.get_args(annotation)
    if typing.get_origin(annotation) is typing.Annotated:
        return _pick(args[0], node)
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    members = [a for a in args if isinstance(a, type) and issubclass(a, BaseModel)]
    if not members:
        return None
    if len(members) == 1:
        return members[0]
    kind = node.get("kind") if isinstance(node, dict) else None
    for m in members:  # without a kind the union cannot choose: pydantic says so
        lit = typing.get_args(m.model_fields["kind"].annotation) if "kind" in m.model_fields else ()
        if kind is not None and kind in lit:
            return m
    return None


def _fields_of(model: Any) -> dict[str, Any]:
    """A model's fields by alias and by name (lambda and lambda_)."""
    return {f.alias or n: f for n, f in model.model_fields.items()} | model.model_fields


def _component_model(group: str, node: Any) -> Any:
    """The section model of the [controller] / [estimator] kind that raw `node` names (its
    default kind if none), or None for a kind that does not resolve."""
    kind = node.get("kind", "smc" if group == "controller" else "ekf") if isinstance(node, dict) \
        else ("smc" if group == "controller" else "ekf")
    if not isinstance(kind, str):
        return None
    try:
        return spec_model(group, kind, ComponentSpec if group == "controller" else EstimatorBase)
    except ComponentError:
        return None


def field_at(loc: tuple[Any, ...], data: dict[str, Any]) -> tuple[type[BaseModel] | None, Any]:
    """(the model class holding the field at `loc`, its FieldInfo or None) for the raw data
    being validated: what an error message needs to name the allowed fields and lengths."""
    import typing

    model: Any = Scenario
    node: Any = data
    fld = None
    parts = [p for p in loc if not (isinstance(p, str) and p in _UNION_TAGS)]
    for i, part in enumerate(parts):
        if isinstance(part, int):
            continue
        if model is None:
            return None, None
        fld = _fields_of(model).get(part)
        if fld is None or i == len(parts) - 1:
            return model, fld
        node = node.get(part) if isinstance(node, dict) else None
        if part in ("controller", "estimator") and model is Scenario:
            model = _component_model(part, node)
            continue
        ann = fld.annotation
        if typing.get_origin(ann) is list:
            nxt = parts[i + 1] if i + 1 < len(parts) else None
            node = node[nxt] if isinstance(node, list) and isinstance(nxt, int) and \
                nxt < len(node) else None
            ann = typing.get_args(ann)[0]
        model = _pick(ann, node)
    return model, fld


MAX_MAGNITUDE = 1e12  # no physical quantity here is larger; 1e200 overflows the filters


_KINDS: dict[Any, set[type]] = {}


def _kinds(annotation: Any) -> set[type]:
    """The scalar types a field (or a tuple's entries) accepts: {float}, {int}, {bool}, {str}
    (memoised where the annotation is hashable)."""
    try:
        found = _KINDS.get(annotation)
    except TypeError:
        return _kinds_of(annotation)
    if found is None:
        found = _KINDS[annotation] = _kinds_of(annotation)
    return found


def _kinds_of(annotation: Any) -> set[type]:
    import types
    import typing

    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin is typing.Annotated:
        return _kinds_of(args[0])
    if origin in (typing.Union, types.UnionType):
        return set().union(*(_kinds_of(a) for a in args))
    if origin is typing.Literal:
        return {type(a) for a in args}
    if annotation in (float, int, bool, str):
        return {annotation}
    if annotation is type(None):
        return {type(None)}
    return set()


def short(value: Any, limit: int = 60) -> str:
    """repr(value), cut to `limit` characters: an error line stays one short line."""
    text = repr(value)
    return text if len(text) <= limit else text[:limit - 5] + "...'" * isinstance(value, str) + \
        "..." * (not isinstance(value, str))


def _scalar_error(annotation: Any, value: Any) -> str | None:
    """Why `value` is not what the field takes without coercion, or None."""
    kinds = _kinds(annotation)
    if not kinds:
        return None  # a type this check does not know: pydantic decides
    what = {bool: "a boolean", str: "a string", int: "an integer", float: "a number",
            type(None): "nothing"}
    if isinstance(value, bool):
        ok = bool in kinds
    elif isinstance(value, int):
        ok = bool(kinds & {int, float})
        if ok and int not in kinds and abs(value) > MAX_MAGNITUDE:
            return f"expected a magnitude of at most {MAX_MAGNITUDE:g}, got {short(value)}"
    elif isinstance(value, float):
        ok = float in kinds
        if ok and abs(value) > MAX_MAGNITUDE and value == value and abs(value) != float("inf"):
            return f"expected a magnitude of at most {MAX_MAGNITUDE:g}, got {short(value)}"
    elif isinstance(value, str):
        ok = str in kinds
    else:
        return None
    if ok:
        return None
    expected = " or ".join(what[k] for k in (float, int, bool, str)
                           if k in kinds and not (k is int and float in kinds))
    if type(None) in kinds:  # TOML has no null: an optional field is left out
        expected = f"{expected} (or the field left out)" if expected else "the field left out"
    return f"expected {expected}, got {short(value)} ({what.get(type(value), type(value).__name__)})"


def check_types(data: dict[str, Any]) -> None:
    """Refuse what pydantic would quietly coerce: a string or a boolean where a number is
    expected ("1.5", true), a number where a boolean or a string is, an integer field given a
    fraction, and magnitudes beyond MAX_MAGNITUDE. ScenarioError naming the field."""
    import typing

    def walk(model: Any, node: dict[str, Any], path: str) -> None:
        fields = _fields_of(model)
        for key, value in node.items():
            fld = fields.get(key) if isinstance(key, str) else None
            if fld is None:
                continue  # unknown: the model's own check names it
            where = f"{path}{key}"
            ann = fld.annotation
            if isinstance(value, dict):
                if model is Scenario and key in ("controller", "estimator"):
                    sub = _component_model(key, value)
                else:
                    sub = _pick(ann, value)
                if sub is not None:
                    walk(sub, value, where + ".")
                continue
            if isinstance(value, list):
                most = next((m.max_length for m in fld.metadata if hasattr(m, "max_length")), None)
                if most is not None and len(value) > most:
                    raise ScenarioError(f"{where}: {len(value)} entries, at most {most} allowed",
                                        tuple(where.split(".")))
                ann = _strip(ann)
                if typing.get_origin(ann) not in (list, tuple):  # Optional[tuple[...]]: the tuple
                    ann = next((a for a in typing.get_args(ann)
                                if typing.get_origin(_strip(a)) in (list, tuple)), ann)
                origin, args = typing.get_origin(_strip(ann)), typing.get_args(_strip(ann))
                if origin is list and args:
                    for i, item in enumerate(value):
                        sub = _pick(args[0], item) if isinstance(item, dict) else None
                        if sub is not None:
                            walk(sub, item, f"{where}.{i}.")
                elif origin is tuple and args:
                    for i, item in enumerate(value):
                        elem = args[min(i, len(args) - 1)] if args[-1] is not Ellipsis else args[0]
                        err = _scalar_error(elem, item)
                        if err:
                            raise ScenarioError(f"{where}.{i}: {err}", (*where.split("."), i))
                continue
            err = _scalar_error(ann, value)
            if err:
                raise ScenarioError(f"{where}: {err}", tuple(where.split(".")))

    walk(Scenario, data, "")


def _strip(annotation: Any) -> Any:
    import typing

    while typing.get_origin(annotation) is typing.Annotated:
        annotation = typing.get_args(annotation)[0]
    return annotation


def _components(fld: Any) -> str:
    """'x, y, z' from a vector field's description, e.g. 'mean wind (x, y, z) [m/s]'."""
    import re

    found = re.search(r"\(([^()]*,[^()]*)\)", fld.description or "") if fld is not None else None
    return found.group(1) if found else ""


def _format_error(err: ValidationError, data: dict[str, Any] | None = None) -> str:
    import typing

    e = err.errors()[0]
    loc = ".".join(str(p) for p in e["loc"] if not (isinstance(p, str) and p in _UNION_TAGS))
    model, fld = field_at(tuple(e["loc"]), data) if data is not None else (None, None)
    args = typing.get_args(fld.annotation) if fld is not None else ()
    if fld is not None and typing.get_origin(fld.annotation) is tuple and args and \
            Ellipsis not in args and e["type"] in ("missing", "too_long", "tuple_type"):
        field = loc.rsplit(".", 1)[0] if e["loc"] and isinstance(e["loc"][-1], int) else loc
        value = e.get("input")
        what = _components(fld)
        got = (f"got {len(value)}" if isinstance(value, list | tuple) else
               f"got {short(value)}" if e["type"] != "missing" else "got fewer")
        if e["type"] == "missing" and isinstance(e["loc"][-1], int):
            got = f"got {e['loc'][-1]}"
        return f"{field}: expected {len(args)} values" + (f" ({what})" if what else "") + f", {got}"
    if e["type"] == "extra_forbidden" and model is not None:
        names = sorted({f.alias or n for n, f in model.model_fields.items()})
        return (f"{loc}: unknown field{did_you_mean(e['loc'][-1], names)} (its section has: "
                f"{', '.join(names)})")
    msg = e["msg"]
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, "):]
    extra = f" (got {short(e['input'])})" if e["type"] not in ("missing", "extra_forbidden") and \
        not isinstance(e.get("input"), dict | list) else ""
    if e["type"] == "extra_forbidden":
        msg = "unknown field"
    if e["type"] == "missing" and e["loc"] and isinstance(e["loc"][-1], int):
        loc = loc.rsplit(".", 1)[0]
        msg, extra = f"too few values (value {e['loc'][-1]} is missing)", ""
    if loc and msg.startswith(f"{loc}."):  # the message names its field already
        return msg
    import re

    inner = re.match(r"([a-z_][a-z0-9_]*): ", msg)
    if loc and inner and model is not None:  # a section's own check naming one of its fields
        return f"{loc}.{msg}"
    return f"{loc}: {msg}{extra}" if loc else f"{msg}{extra}"


_UNION_TAGS = {"hover", "step", "waypoints", "climb", "circle", "helix", "lemniscate",
               "constant", "ramp", "sinusoid", "gust"}


def packaged_scenarios() -> dict[str, str]:
    """Names of the scenarios shipped with the package, with their descriptions."""
    out = {}
    for entry in sorted(resources.files(PACKAGED).iterdir(), key=lambda e: e.name):
        if entry.name.endswith(".toml"):
            data = tomllib.loads(entry.read_text())
            out[entry.name[:-5]] = str(data.get("description", "")).strip().split("\n")[0]
    return out


def _read_source(source: str | Path) -> tuple[dict[str, Any], str]:
    path = Path(source)
    if len(str(source)) > 4096:
        raise ScenarioError(f"scenario: a name or path of {len(str(source))} characters "
                            "(at most 4096)")
    try:
        missing = path.suffix != ".toml" and not path.exists()
    except OSError as exc:  # e.g. a file name longer than the file system allows
        raise ScenarioError(f"scenario: not a usable name or path ({exc.strerror or exc})") from None
    if missing:
        pkg = resources.files(PACKAGED) / f"{source}.toml"
        if pkg.is_file():
            text = pkg.read_text()
            where = f"packaged scenario {source!r}"
        else:
            names = list(packaged_scenarios())
            raise ScenarioError(f"scenario: no file or packaged scenario {str(source)!r}"
                                f"{did_you_mean(str(source)[:200], names)} "
                                f"(packaged: {', '.join(names)})")
    else:
        try:
            if path.exists() and not path.is_file():
                raise ScenarioError(f"scenario: {path} is not a regular file")
            if path.exists() and path.stat().st_size > 4 * MAX_TEXT:
                raise ScenarioError(f"scenario: {path} has {path.stat().st_size} bytes, at most "
                                    f"{MAX_TEXT} characters")
            text = path.read_text()
        except FileNotFoundError:
            raise ScenarioError(f"scenario: file not found: {path}") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise ScenarioError(f"scenario: cannot read {path}: {exc}") from None
        where = str(path)
    if len(text) > MAX_TEXT:
        raise ScenarioError(f"scenario: {where} has {len(text)} characters, at most {MAX_TEXT}")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"scenario: {where} is not valid TOML: {exc}") from None
    except RecursionError:
        raise ScenarioError(f"scenario: {where} is nested too deeply (at most {MAX_DEPTH} "
                            "levels)") from None
    check_shape(data, "")
    return data, where


def parse_override(item: str) -> tuple[list[str], Any]:
    """'a.b=value' -> (['a', 'b'], value); the value is read as TOML, else kept as a string."""
    if "=" not in item:
        raise ScenarioError(f"--set {item!r}: expected key=value, e.g. controller.switching=sign")
    key, raw = item.split("=", 1)
    keys = [k.strip() for k in key.strip().split(".")]
    if not all(keys):
        raise ScenarioError(f"--set {item!r}: empty key")
    if len(item) > MAX_TEXT or len(keys) > MAX_DEPTH:
        raise ScenarioError(f"--set {item[:60]!r}...: too long (at most {MAX_TEXT} characters "
                            f"and {MAX_DEPTH} key parts)")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    except RecursionError:
        raise ScenarioError(f"--set {key.strip()}: the value is nested too deeply "
                            f"(at most {MAX_DEPTH} levels)") from None
    check_shape(value, f"--set {key.strip()}")
    return keys, value


def apply_overrides(data: dict[str, Any], overrides: list[str],
                    resolved: Any = None) -> dict[str, Any]:
    """Return a copy of data with each 'key.path=value' set (lists indexed by number).

    `resolved()`, if given, returns the scenario with every default filled in: an index into
    a field the data leaves at its default (controller.k.0=2) starts from that default.
    """
    data = _lists(data)
    for item in overrides:
        keys, value = parse_override(item)
        node: Any = data
        for i, k in enumerate(keys[:-1]):
            if isinstance(node, dict) and k not in node and keys[i + 1].isdigit() and resolved:
                default: Any = resolved()
                for part in keys[:i + 1]:
                    default = default.get(part) if isinstance(default, dict) else None
                if isinstance(default, list | tuple):
                    node[k] = _lists(list(default))
            if isinstance(node, list):
                try:
                    node = node[int(k)]
                except (ValueError, IndexError):
                    raise ScenarioError(f"--set {item!r}: {'.'.join(keys[:i + 1])} is not a valid "
                                        f"index (0..{len(node) - 1})") from None
            elif not isinstance(node, dict):
                raise ScenarioError(f"--set {item!r}: {'.'.join(keys[:i])} is a value, not a table "
                                    "or an array")
            else:
                nxt = node.setdefault(k, {})
                if not isinstance(nxt, dict | list):
                    raise ScenarioError(f"--set {item!r}: {'.'.join(keys[:i + 1])} is not a table")
                node = nxt
        last = keys[-1]
        if not isinstance(node, dict | list):
            raise ScenarioError(f"--set {item!r}: {'.'.join(keys[:-1])} is a value, not a table "
                                "or an array")
        if isinstance(node, list):
            try:
                node[int(last)] = value
            except (ValueError, IndexError):
                raise ScenarioError(f"--set {item!r}: {last} is not a valid index of "
                                    f"{'.'.join(keys[:-1])} (0..{len(node) - 1})") from None
        else:
            node[last] = value
    return data


def validate_scenario(data: dict[str, Any]) -> Scenario:
    """Validate plain data into a Scenario or raise a one-line ScenarioError: its shape
    (check_shape), its types without coercion (check_types), then the models."""
    check_shape(data, "")
    check_types(data)
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        loc = tuple(p for p in exc.errors()[0]["loc"] if not (isinstance(p, str) and p in _UNION_TAGS))
        raise ScenarioError(_format_error(exc, data), loc) from None


def line_of(text: str, loc: tuple[Any, ...]) -> int | None:
    """The line (1-based) of a TOML text that sets the field at `loc` (('simulation', 'dt'),
    ('disturbances', 1, 'start')), else of its table, else None."""
    import re

    want = [str(p) for p in loc]
    table: list[str] = []
    counts: dict[str, int] = {}
    best = None
    for n, raw in enumerate(text.splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        head = re.fullmatch(r"\[\[\s*([^\]]+?)\s*\]\]", line) or re.fullmatch(r"\[\s*([^\]]+?)\s*\]", line)
        if head:
            name = head.group(1).replace(" ", "")
            table = name.split(".")
            if line.startswith("[["):
                counts[name] = counts.get(name, -1) + 1
                table = [*table, str(counts[name])]
            if table == want[:len(table)] and best is None or table == want:
                best = n
            continue
        key = re.match(r"([A-Za-z0-9_.\-\"' ]+?)\s*=", line)
        if key:
            path = table + [k.strip().strip("\"'") for k in key.group(1).split(".")]
            indexed = 1 if want and want[-1].isdigit() else 0  # k = [...] holds k.2
            if path == want[:len(path)] and len(path) >= len(want) - indexed:
                return n
    return best


def load_scenario(source: str | Path = "paper", overrides: list[str] | None = None,
                  seed: int | None = None) -> Scenario:
    """Read a scenario file or packaged scenario name, apply overrides and a seed, validate."""
    data, where = _read_source(source)
    try:
        if overrides:
            import functools

            plain = data
            data = apply_overrides(data, overrides, resolved=functools.cache(
                lambda: validate_scenario(plain).to_dict()))
        if seed is not None:
            data = apply_overrides(data, [f"simulation.seed={int(seed)}"])
        return validate_scenario(data)
    except ScenarioError as exc:
        set_here = any(exc.loc[:len(k)] == tuple(k) or tuple(k) == exc.loc[:len(k)]
                       for k in (parse_override(o)[0] for o in overrides or []))
        if not exc.loc or set_here or where.startswith("packaged"):
            raise
        try:
            line = line_of(Path(source).read_text(), exc.loc)
        except OSError:
            line = None
        if line is None:
            raise
        raise ScenarioError(f"{exc} ({where}, line {line})", exc.loc) from None



class FieldRow(NamedTuple):
    """One scenario field as `quadsmc fields` lists it."""

    path: str         # dotted, as --set takes it: controller.k, disturbances.0.start
    type: str         # float, int, bool, one of (...), 6 floats, ...
    value: Any        # in this scenario
    default: Any      # the field's own default
    bounds: str       # the allowed range, e.g. '> 0, <= 0.1'
    unit: str         # from the description's [unit], '' where it has none
    description: str


_BOUND_SIGNS = (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<="))


def bounds_text(fld: Any) -> str:
    """A field's allowed range from its constraints, e.g. '> 0, <= 0.1'."""
    def num(v: Any) -> str:
        return str(v) if isinstance(v, int) else f"{v:g}"

    return ", ".join(f"{sign} {num(getattr(m, attr))}" for m in fld.metadata
                     for attr, sign in _BOUND_SIGNS if hasattr(m, attr))


def _type_name(annotation: Any) -> str:
    import typing

    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin is typing.Literal:
        return "one of " + ", ".join(repr(a) for a in args)
    if origin is tuple and args and all(a is args[0] for a in args):
        return f"{len(args)} {_type_name(args[0])}s"
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        named = [_type_name(a) for a in args if a is not type(None)]
        optional = " (optional)" if len(named) < len(args) else ""  # TOML has no null: leave it out
        return " or ".join(named) + optional
    return getattr(annotation, "__name__", str(annotation).replace("typing.", ""))


def field_rows(scenario: Scenario, prefix: str = "") -> list[FieldRow]:
    """Every field of a resolved scenario (its controller, estimator, references and
    disturbances as configured there) under the dotted `prefix`, with type, value, default,
    range and unit; the fields a component kind has appear when the scenario uses that kind."""
    import re

    rows: list[FieldRow] = []

    def walk(model: BaseModel, path: str) -> None:
        for name, fld in type(model).model_fields.items():
            key = f"{path}{fld.alias or name}"
            value = getattr(model, name)
            if isinstance(value, BaseModel):
                walk(value, key + ".")
                continue
            if isinstance(value, list | tuple) and value and all(isinstance(v, BaseModel) for v in value):
                for i, v in enumerate(value):
                    walk(v, f"{key}.{i}.")
                continue
            bounds = bounds_text(fld)
            desc = fld.description or ""
            unit = re.search(r"\[([^\[\]]+)\][^\[]*$", desc)  # the last [unit]
            default = fld.get_default(call_default_factory=True)
            rows.append(FieldRow(key, _type_name(fld.annotation), value,
                                 default.model_dump() if isinstance(default, BaseModel) else default,
                                 bounds, unit.group(1) if unit else "", desc))

    walk(scenario, "")
    prefix = prefix.strip(".")
    return [r for r in rows if not prefix or r.path == prefix or r.path.startswith(prefix + ".")]


def commented_toml(scenario: Scenario) -> str:
    """The resolved scenario as a TOML starting file: every field at its value, each with its
    description, unit and allowed range as a comment; vectors inline. `load_scenario` reads it
    back to an equal Scenario."""
    import tomlkit

    def comment(fld: Any) -> str:
        bounds = bounds_text(fld)
        text = " ".join((fld.description or "").split())
        return "; ".join(x for x in (text, bounds) if x)

    def fill(table: Any, model: BaseModel) -> None:
        scalars, tables, arrays = [], [], []
        for name, fld in type(model).model_fields.items():
            value = getattr(model, name)
            key = fld.alias or name
            if isinstance(value, BaseModel):
                tables.append((key, fld, value))
            elif isinstance(value, list) and value and all(isinstance(v, BaseModel) for v in value):
                arrays.append((key, fld, value))
            else:
                scalars.append((key, fld, value))
        for key, fld, value in scalars:  # a table's own keys come before its sub-tables
            if value is None:  # TOML has no null: unset, shown as a comment to fill in
                table.add(tomlkit.comment(f"{key} = (unset)  # {comment(fld)}"))
                continue
            item = tomlkit.item(_tomlable(value))
            if isinstance(value, str) and "\n" in value:
                item = tomlkit.string(value, multiline=True)
            c = comment(fld)
            if c:
                item.comment(c)
            table.add(key, item)
        for key, fld, value in tables:
            sub = tomlkit.table()
            if fld.description:
                sub.comment(" ".join(fld.description.split()))
            fill(sub, value)
            table.add(key, sub)
        for key, _fld, values in arrays:
            aot = tomlkit.aot()
            for v in values:
                sub = tomlkit.table()
                fill(sub, v)
                aot.append(sub)
            table.add(key, aot)

    doc = tomlkit.document()
    doc.add(tomlkit.comment(f"quadsmc scenario {scenario.name!r}: every field, at its value here."))
    doc.add(tomlkit.comment("Edit and fly it with `quadsmc run FILE`; `quadsmc fields` lists "
                            "each field's type, unit and range."))
    fill(doc, scenario)
    return tomlkit.dumps(doc)
