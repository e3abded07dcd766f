"""Leg types of the Aqua hexapod: RHex semicircular legs and Ninja off-centre cage legs.

Thesis ch. 4: the semicircular RHex leg has no stable static stance (the contact point is not
under the hip, so standing costs a sustained current) and needs about 1.96 A to stand up; the
Ninja leg is a circular cage turning off centre around a flipper: it stands with the contact
point under the hip (0 A idle), stands up with about 0.65 A, rolls more like a wheel (faster at
high fc, less slip) but is heavier (more energy per metre).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

GRAVITY_MPS2 = 9.81
BODY_MASS_KG = 16.4  # facts.json robot.mass_kg
BODY_SIZE_M: tuple[float, float, float] = (0.64, 0.21, 0.12)  # facts.json robot.body_size_m
# Hip positions along the body (m, forward of the body centre) of the front, middle and rear
# leg pairs: just inside the 0.64 m shell. The one home of the body's geometry: the
# simulator puts each foot on the ground under its hip (a boundary reaches the front legs
# 0.48 m before the rear ones), the 3D view draws the legs there.
HIP_X_BY_ROW_M: tuple[float, float, float] = (0.24, 0.0, -0.24)
# Per leg in facts.json leg order (left front, left middle, left rear, right front, ...).
LEG_X_M: tuple[float, ...] = HIP_X_BY_ROW_M + HIP_X_BY_ROW_M
LEG_TYPES: tuple[str, ...] = ("rhex", "ninja")


@dataclass(frozen=True, slots=True)
class LegType:
    """Mechanical properties of one leg type.

    Attributes
    ----------
    name : str
    compliance_span_rad : float
        Arc of the leg that can touch the ground (facts.json compliance_span_deg).
    stride_m : float
        Nominal distance the body moves per leg cycle without slip (m); about the leg's
        rolling circumference.
    current_scale : float
        Multiplier on the stance current (heavier leg: more current).
    high_fc_slip_per_hz : float
        Extra slip per Hz above 1.5 Hz on hard ground (RHex legs bounce and slip).
    lever_m : float
        Horizontal distance from hip to contact point when standing (m): sets idle current.
    stand_lever_m : float
        Largest lever arm while standing up from sitting (m): sets the sit-to-stand peak.
    """

    name: str
    compliance_span_rad: float
    stride_m: float
    current_scale: float
    high_fc_slip_per_hz: float
    lever_m: float
    stand_lever_m: float


# Torque constant at the leg (after the gearbox) and the share of the weight each leg holds
# when all six stand. Chosen with the lever arms so that the sit-to-stand peaks come out at
# the thesis's 1.96 A (RHex) and 0.65 A (Ninja), ch. 4.
TORQUE_CONST_NM_PER_A = 1.6
_STAND_SHARE = 1.0 / 6.0

_LEGS: dict[str, LegType] = {
    "rhex": LegType("rhex", compliance_span_rad=math.radians(78.39), stride_m=0.628,
                    current_scale=1.0, high_fc_slip_per_hz=0.05, lever_m=0.02,
                    stand_lever_m=0.1045),
    "ninja": LegType("ninja", compliance_span_rad=math.radians(120.9), stride_m=0.66,
                     current_scale=1.25, high_fc_slip_per_hz=0.0, lever_m=0.0,
                     stand_lever_m=0.0387),
}


def get_leg_type(name: str) -> LegType:
    """The leg type called ``name`` (``"rhex"`` or ``"ninja"``); ValueError otherwise."""
    try:
        return _LEGS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown leg_type {name!r}; valid leg types: {list(LEG_TYPES)}") \
            from None


def idle_current_a(leg: LegType) -> float:
    """Motor current (A) per leg while standing still: holding torque over the lever arm."""
    torque = BODY_MASS_KG * GRAVITY_MPS2 * _STAND_SHARE * leg.lever_m
    return torque / TORQUE_CONST_NM_PER_A


def sit_to_stand(leg: LegType, *, duration_s: float = 1.5, rate_hz: float = 50.0,
                 seed: int = 0) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Leg motor current while the robot stands up from sitting on its belly.

    The legs rotate from pointing up to standing; the torque to lift the body is the weight
    share times the lever arm, which grows then shrinks as the leg comes under the hip
    (``sin`` of the rotation), plus a little friction and sensor noise.

    Returns
    -------
    t_s : ndarray, shape (n,)
        Time (s).
    current_a : ndarray, shape (n,)
        Current of one leg (A).
    """
    n = int(round(duration_s * rate_hz)) + 1
    t = np.arange(n) / rate_hz
    progress = np.clip(t / duration_s, 0.0, 1.0)
    # Lifting happens in the second half of the rotation, when the leg meets the ground.
    lift = np.clip(2.0 * progress - 1.0, 0.0, 1.0)
    lever = leg.stand_lever_m * np.sin(np.pi * lift) + leg.lever_m * lift
    torque = BODY_MASS_KG * GRAVITY_MPS2 * _STAND_SHARE * lever
    rng = np.random.default_rng([seed, 0x57])
    current = torque / TORQUE_CONST_NM_PER_A + 0.01 * rng.standard_normal(n)
    return t, current
