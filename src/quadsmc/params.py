"""Physical parameters of the quadrotor.

The paper's Table 1 gives only the mass m = 0.52 kg, the arm length l = 0.205 m and
g = 9.81 m/s^2 (its component masses, 4 x 0.10 kg + 0.60 kg = 1.0 kg, contradict m and are a
misprint). Inertias, the thrust coefficient k_i of eq. 5 and the rotor drag coefficient are
*not the paper's*: the `paper` preset uses a documented, plausible set for a 0.205 m-arm
airframe (values used for such a quadrotor in public SMC code), and a rotor speed limit
that gives a thrust-to-weight ratio of about 3.7.

Pure functions take the parameters as a flat float64 vector (`QuadParams.vector()`),
indexed by the constants below, so that they stay compilable and vectorisable.
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

# Indices into the flat parameter vector. The first nine describe the vehicle as the paper
# model, the controller and the EKF know it; the rest only the rigid-body plant uses.
P_M, P_L, P_G, P_IXX, P_IYY, P_IZZ, P_B, P_D, P_WMAX = range(9)
P_TAU_M, P_JR, P_KT, P_KR = range(9, 13)
N_PARAMS = 9
N_PLANT_PARAMS = 13


class QuadParams(BaseModel):
    """Validated physical parameters (SI units)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    m: float = Field(0.52, gt=0.0, le=100.0, description="total mass [kg] (Table 1)")
    l: float = Field(0.205, gt=0.0, le=5.0, description="arm length, motor to centre [m] (Table 1)")
    g: float = Field(9.81, gt=0.0, le=30.0, description="gravitational acceleration [m/s^2]")
    Ixx: float = Field(3.8278e-3, gt=0.0, le=10.0, description="roll inertia [kg m^2] (not the paper's)")
    Iyy: float = Field(3.8278e-3, gt=0.0, le=10.0, description="pitch inertia [kg m^2] (not the paper's)")
    Izz: float = Field(7.1345e-3, gt=0.0, le=10.0, description="yaw inertia [kg m^2] (not the paper's)")
    b: float = Field(
        2.9842e-5, gt=0.0, le=1.0, description="thrust coefficient k_i of eq. 5 [N s^2] (not the paper's)"
    )
    d: float = Field(
        3.2320e-7, gt=0.0, le=1.0, description="rotor drag-torque coefficient [N m s^2] (not the paper's)"
    )
    w_max: float = Field(400.0, gt=0.0, le=1.0e5, description="maximum rotor speed [rad/s]")

    def vector(self) -> np.ndarray:
        """The flat parameter vector, indexed by P_M, P_L, ... ."""
        p = np.empty(N_PARAMS)
        p[P_M], p[P_L], p[P_G] = self.m, self.l, self.g
        p[P_IXX], p[P_IYY], p[P_IZZ] = self.Ixx, self.Iyy, self.Izz
        p[P_B], p[P_D], p[P_WMAX] = self.b, self.d, self.w_max
        return p

    @property
    def hover_rotor_speed(self) -> float:
        """Rotor speed [rad/s] at which four rotors carry m g."""
        return math.sqrt(self.m * self.g / (4.0 * self.b))

    @property
    def max_thrust(self) -> float:
        """Total thrust [N] with all rotors at w_max."""
        return 4.0 * self.b * self.w_max**2


PRESETS: dict[str, QuadParams] = {"paper": QuadParams()}
