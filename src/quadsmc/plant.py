"""The true plant the loop integrates: the paper's model (eq. 14) or the rigid body.

Plant state s (16): X in the eq. 12 order, then the four rotor speeds. On the paper plant the
rotors follow their commands at once; on the rigid body they lag (rigid_body.py). The plant
uses its own parameters pp (model error: they may differ from the controller's and the EKF's).
Wind acts through drag on the rigid body, and as the force k_t v_wind on the paper plant.
"""

from __future__ import annotations

from typing import Literal, NamedTuple

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from quadsmc.disturbances import disturbance_wrench_into, wrench_to_accel_into
from quadsmc.linalg import put
from quadsmc.mixer import unmix_into
from quadsmc.model import rk4_step_into
from quadsmc.params import (
    N_PARAMS,
    N_PLANT_PARAMS,
    P_B,
    P_D,
    P_IXX,
    P_IYY,
    P_IZZ,
    P_JR,
    P_KR,
    P_KT,
    P_L,
    P_M,
    P_TAU_M,
    QuadParams,
)
from quadsmc.rigid_body import rigid_body_rk4_step_into


class PlantSpec(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    kind: Literal["paper", "rigid_body"] = Field(
        "paper", description="the true plant: the paper's model (eq. 14) or a Newton-Euler rigid body")
    mass_scale: float = Field(1.0, ge=0.1, le=10.0,
                              description="true mass / vehicle.m (model error; the controller and EKF "
                              "keep vehicle.*) [-]")
    inertia_scale: float = Field(1.0, ge=0.1, le=10.0, description="true inertias / vehicle.I* [-]")
    thrust_scale: float = Field(1.0, ge=0.1, le=10.0, description="true b (and d) / vehicle.b [-]")
    arm_scale: float = Field(1.0, ge=0.1, le=10.0, description="true arm length / vehicle.l [-]")
    motor_time_constant: float = Field(0.02, ge=0.0, le=1.0,
                                       description="first-order rotor lag, rigid body only (0: none) [s]")
    rotor_inertia: float = Field(6e-5, ge=0.0, le=1.0,
                                 description="rotor inertia for the gyroscopic torque, rigid body [kg m^2]")
    linear_drag: float = Field(0.1, ge=0.0, le=100.0,
                               description="translational drag k_t (rigid body: -k_t (v - wind); paper "
                               "plant: wind force k_t wind) [N s/m]")
    angular_drag: float = Field(1e-4, ge=0.0, le=10.0,
                                description="rotational drag k_r, rigid body only [N m s/rad]")

    def vector(self, vehicle: QuadParams) -> np.ndarray:
        """The true plant's parameter vector (params.N_PLANT_PARAMS entries)."""
        pp = np.zeros(N_PLANT_PARAMS)
        pp[:N_PARAMS] = vehicle.vector()
        pp[P_M] *= self.mass_scale
        pp[P_L] *= self.arm_scale
        for i in (P_IXX, P_IYY, P_IZZ):
            pp[i] *= self.inertia_scale
        pp[P_B] *= self.thrust_scale
        pp[P_D] *= self.thrust_scale
        pp[P_TAU_M], pp[P_JR] = self.motor_time_constant, self.rotor_inertia
        pp[P_KT], pp[P_KR] = self.linear_drag, self.angular_drag
        return pp


class PlantConfig(NamedTuple):
    """The plant components' record: the true plant's parameters and the disturbance table."""

    pp: np.ndarray     # params.N_PLANT_PARAMS entries (PlantSpec.vector)
    table: np.ndarray  # disturbances.encode_table


def plant_init(cfg: PlantConfig, X: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Plant state [X, rotor speeds]: the rotors start at their first command."""
    s = np.empty(16)
    s[0:12] = X
    s[12:16] = w
    return s


def external_input_into(cfg: PlantConfig, t: float, wind: np.ndarray, wrench: np.ndarray,
                        D: np.ndarray) -> None:
    """The disturbance wrench at t and the generalised acceleration D it gives, wind force
    k_t wind included (what the paper plant feels of the wind; the rigid body feels it as
    drag), written into wrench (6) and D (6)."""
    disturbance_wrench_into(t, cfg.table, wrench)
    wrench_to_accel_into(wrench, cfg.pp, D)
    kt_m = cfg.pp[P_KT] / cfg.pp[P_M]
    for i in range(3):
        D[i] += kt_m * wind[i]


def paper_plant_step(cfg: PlantConfig, s: np.ndarray, w_cmd: np.ndarray, t: float,
                     wind: np.ndarray, dt: float
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One RK4 step of eq. 14 with the rotors at their command. Returns (s as flown, new s,
    the inputs U the rotors give at the start, the external generalised acceleration D)
    (`paper_plant_step_into`)."""
    s1, work = plant_work(cfg, s)
    s0, U, D = np.empty(16), np.empty(4), np.empty(6)
    paper_plant_step_into(cfg, s, w_cmd, t, wind, dt, s1, s0, U, D, work)
    return s0, s1, U, D


class PlantWork(NamedTuple):
    """A plant's scratch (`plant_work`)."""

    wrench: np.ndarray  # (6,)
    kv: np.ndarray      # (4, 12) the paper plant's RK4 stages
    rk: np.ndarray      # (6, 16) the rigid body's (rigid_body.rigid_body_rk4_step_into)


def plant_work(cfg: PlantConfig, s: np.ndarray) -> tuple[np.ndarray, PlantWork]:
    """(a second state to write into, the scratch): what the loop makes once per flight."""
    return s.copy(), PlantWork(np.empty(6), np.empty((4, 12)), np.empty((6, 16)))


def paper_plant_step_into(cfg: PlantConfig, s: np.ndarray, w_cmd: np.ndarray, t: float,
                          wind: np.ndarray, dt: float, sn: np.ndarray, s_now: np.ndarray,
                          U: np.ndarray, D: np.ndarray, work: PlantWork) -> np.ndarray:
    """`paper_plant_step` written into sn (the new s, returned; not s), s_now (s as flown), U
    and D."""
    for i in range(12):
        s_now[i] = s[i]
    for i in range(4):
        s_now[12 + i] = w_cmd[i]
    external_input_into(cfg, t, wind, work.wrench, D)
    unmix_into(w_cmd, s_now[0:12], cfg.pp, U)
    rk4_step_into(s_now[0:12], U, cfg.pp, D, dt, False, sn[0:12], work.kv)
    for i in range(4):
        sn[12 + i] = w_cmd[i]
    return sn


def rigid_plant_step(cfg: PlantConfig, s: np.ndarray, w_cmd: np.ndarray, t: float,
                     wind: np.ndarray, dt: float
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One RK4 step of the rigid body (rigid_body.py), rotors lagging their command; returns as
    `paper_plant_step` (U: what the rotors give at the start of the step) (`rigid_plant_step_into`)."""
    s1, work = plant_work(cfg, s)
    s0, U, D = np.empty(16), np.empty(4), np.empty(6)
    rigid_plant_step_into(cfg, s, w_cmd, t, wind, dt, s1, s0, U, D, work)
    return s0, s1, U, D


def rigid_plant_step_into(cfg: PlantConfig, s: np.ndarray, w_cmd: np.ndarray, t: float,
                          wind: np.ndarray, dt: float, sn: np.ndarray, s_now: np.ndarray,
                          U: np.ndarray, D: np.ndarray, work: PlantWork) -> np.ndarray:
    """`rigid_plant_step` written into sn (the new s, returned; not s), s_now, U and D."""
    put(s_now, s)
    external_input_into(cfg, t, wind, work.wrench, D)
    unmix_into(s_now[12:16], s_now[0:12], cfg.pp, U)
    rigid_body_rk4_step_into(s_now, w_cmd, cfg.pp, work.wrench[0:3], work.wrench[3:6], wind, dt,
                             sn, work.rk)
    return sn


class PaperPlant:
    """The paper's model, eq. 14 (Castillo), integrated by RK4; rotors follow commands at once."""

    init = staticmethod(plant_init)
    step = staticmethod(paper_plant_step)
    work = staticmethod(plant_work)
    step_into = staticmethod(paper_plant_step_into)


class RigidBodyPlant:
    """Newton-Euler rigid body with the ZYX rotation, motor lag, drag (rigid_body.py)."""

    init = staticmethod(plant_init)
    step = staticmethod(rigid_plant_step)
    work = staticmethod(plant_work)
    step_into = staticmethod(rigid_plant_step_into)


PLANTS = {"paper": PaperPlant, "rigid_body": RigidBodyPlant}
