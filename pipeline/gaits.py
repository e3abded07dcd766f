"""Gaits of an Aqua / RHex hexapod and the clock that turns a gait into leg angles.

Three leg patterns (thesis sec. 3.1, 4.2.3, 4.1):

- ``buehler_tripod``: the RHex Buehler clock. Each leg is in stance for ``ts = duty * tc``,
  sweeping ``sweep_rad`` centred on ``offset_rad`` slowly, then swings the remaining
  ``2*pi - sweep_rad`` fast. Tripod B runs half a cycle behind tripod A.
- ``wheel_tripod``: constant angular velocity ``2*pi*fc``, tripods still half a cycle apart.
- ``swim``: flipper oscillation ``amplitude * cos(2*pi*fc*t + phase) + offset``; the thesis's
  "middle-off" swim gait holds the middle legs still.

Walking angles are returned unwrapped (they grow by ``2*pi`` per cycle); an encoder reading is
``wrap_angle`` of it. Leg order and tripods follow ``thesis/facts.json``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

LEG_NAMES: tuple[str, ...] = (
    "left_front",
    "left_middle",
    "left_rear",
    "right_front",
    "right_middle",
    "right_rear",
)
TRIPOD_A: tuple[int, ...] = (0, 4, 2)  # left_front, right_middle, left_rear
TRIPOD_B: tuple[int, ...] = (3, 1, 5)  # right_front, left_middle, right_rear
# Phase lag of each leg in cycles: tripod B runs half a cycle behind tripod A.
LEG_PHASE_CYCLES: tuple[float, ...] = (0.0, 0.5, 0.0, 0.5, 0.0, 0.5)
MIDDLE_LEGS: tuple[int, ...] = (1, 4)

Mode = Literal["walk", "swim"]
Pattern = Literal["buehler_tripod", "wheel_tripod", "swim"]
MODES: tuple[str, ...] = ("walk", "swim")
PATTERNS: tuple[str, ...] = ("buehler_tripod", "wheel_tripod", "swim")

FC_RANGE_HZ = (0.5, 3.0)
# RHexLib WalkMachine defaults (facts.json buehler_clock.rhexlib_defaults).
DEFAULT_DUTY = 0.6226
DEFAULT_SWEEP_RAD = 0.6981
DEFAULT_OFFSET_RAD = -0.15
# The thesis's five speed settings and their cycle frequencies (sec. 3.3.2).
SPEED_SETTINGS: tuple[float, ...] = (0.1, 0.2, 0.4, 0.6, 0.8)
SPEED_FC_HZ: tuple[float, ...] = (1.146, 1.187, 1.332, 1.703, 2.05)


def _check_finite(name: str, value: float) -> None:
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        raise ValueError(f"Gait.{name} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"Gait.{name} must be finite, got {value!r}")


@dataclass(frozen=True, slots=True)
class Gait:
    """One gait: a leg pattern and its Buehler-clock or swim parameters.

    Parameters
    ----------
    name : str
        Catalogue name, e.g. ``"A"`` or ``"speed_0.4"``.
    mode : {"walk", "swim"}
    pattern : {"buehler_tripod", "wheel_tripod", "swim"}
    fc_hz : float
        Cycle frequency in Hz, 0.5..3.
    duty_factor : float
        Stance fraction ``ts / tc`` in (0, 1) (walking only; kept for swim for uniformity).
    sweep_rad : float
        Stance sweep angle ``phi_s`` in (0, 2*pi).
    offset_rad : float
        Stance centre ``phi_0`` in rad.
    swim_amplitude_rad, swim_offset_rad : float
        Flipper oscillation amplitude (>= 0) and centre for the swim pattern.
    """

    name: str
    mode: Mode
    pattern: Pattern
    fc_hz: float
    duty_factor: float = DEFAULT_DUTY
    sweep_rad: float = DEFAULT_SWEEP_RAD
    offset_rad: float = DEFAULT_OFFSET_RAD
    swim_amplitude_rad: float = 0.0
    swim_offset_rad: float = 0.0
    description: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"Gait.name must be a non-empty string, got {self.name!r}")
        if self.mode not in MODES:
            raise ValueError(f"Gait.mode must be one of {list(MODES)}, got {self.mode!r}")
        if self.pattern not in PATTERNS:
            raise ValueError(f"Gait.pattern must be one of {list(PATTERNS)}, got {self.pattern!r}")
        if (self.pattern == "swim") != (self.mode == "swim"):
            raise ValueError(
                f"Gait.pattern {self.pattern!r} does not fit Gait.mode {self.mode!r}: "
                "the swim pattern goes with mode 'swim', the tripods with mode 'walk'"
            )
        for name in ("fc_hz", "duty_factor", "sweep_rad", "offset_rad",
                     "swim_amplitude_rad", "swim_offset_rad"):
            _check_finite(name, getattr(self, name))
        lo, hi = FC_RANGE_HZ
        if not lo <= self.fc_hz <= hi:
            raise ValueError(f"Gait.fc_hz must be within {lo}..{hi} Hz, got {self.fc_hz}")
        if not 0.0 < self.duty_factor < 1.0:
            raise ValueError(f"Gait.duty_factor must be in (0, 1), got {self.duty_factor}")
        if not 0.0 < self.sweep_rad < 2 * math.pi:
            raise ValueError(f"Gait.sweep_rad must be in (0, 2*pi), got {self.sweep_rad}")
        if self.swim_amplitude_rad < 0:
            raise ValueError(
                f"Gait.swim_amplitude_rad must be >= 0, got {self.swim_amplitude_rad}"
            )

    @property
    def period_s(self) -> float:
        """Cycle period ``tc = 1 / fc`` in seconds."""
        return 1.0 / self.fc_hz

    def to_dict(self) -> dict[str, object]:
        """Plain-JSON form (used by the wire schemas and recordings)."""
        return {
            "name": self.name, "mode": self.mode, "pattern": self.pattern,
            "fc_hz": self.fc_hz, "duty_factor": self.duty_factor,
            "sweep_rad": self.sweep_rad, "offset_rad": self.offset_rad,
            "swim_amplitude_rad": self.swim_amplitude_rad,
            "swim_offset_rad": self.swim_offset_rad,
        }


def leg_index(leg: int | str) -> int:
    """Index 0..5 of a leg given by index or by name (facts.json leg order)."""
    if isinstance(leg, str):
        if leg not in LEG_NAMES:
            raise ValueError(f"unknown leg {leg!r}; valid legs: {list(LEG_NAMES)}")
        return LEG_NAMES.index(leg)
    if isinstance(leg, (int, np.integer)) and 0 <= int(leg) < 6:
        return int(leg)
    raise ValueError(f"leg must be 0..5 or one of {list(LEG_NAMES)}, got {leg!r}")


def wrap_angle(angle_rad: ArrayLike) -> NDArray[np.float64]:
    """Wrap angles to [-pi, pi), as a one-turn encoder reports them."""
    a = np.asarray(angle_rad, dtype=np.float64)
    return np.mod(a + np.pi, 2 * np.pi) - np.pi


def swim_leg_active(gait: Gait, leg: int) -> bool:
    """Whether a leg oscillates in a swim gait ("middle-off": the middle legs rest)."""
    return leg not in MIDDLE_LEGS


def angle_at_phase(phase_cycles: ArrayLike, gait: Gait, leg: int | str) -> NDArray[np.float64]:
    """Leg angle (rad) at a clock phase given in cycles (unwrapped for walking gaits).

    Parameters
    ----------
    phase_cycles : array_like, shape (n,)
        Clock phase of tripod A in cycles (``fc * t`` for a constant gait).
    gait : Gait
    leg : int or str

    Returns
    -------
    ndarray, shape (n,)
    """
    i = leg_index(leg)
    p = np.asarray(phase_cycles, dtype=np.float64)
    if gait.pattern == "swim":
        if not swim_leg_active(gait, i):
            return np.full_like(p, gait.swim_offset_rad)
        # Left and right flippers in phase, front and rear half a cycle apart: net thrust
        # forward with little pitching.
        lag = 0.5 if i in (2, 5) else 0.0
        return gait.swim_amplitude_rad * np.cos(2 * np.pi * (p - lag)) + gait.swim_offset_rad
    q = p - LEG_PHASE_CYCLES[i]
    cycles = np.floor(q)
    frac = q - cycles
    start = gait.offset_rad - gait.sweep_rad / 2
    if gait.pattern == "wheel_tripod":
        within = 2 * np.pi * frac
    else:
        d = gait.duty_factor
        within = np.where(
            frac < d,
            gait.sweep_rad * frac / d,
            gait.sweep_rad + (2 * np.pi - gait.sweep_rad) * (frac - d) / (1 - d),
        )
    result: NDArray[np.float64] = start + 2 * np.pi * cycles + within
    return result


def buehler_angle(t: ArrayLike, gait: Gait, leg: int | str) -> NDArray[np.float64]:
    """Leg angle (rad) of ``leg`` at times ``t`` (s) for a gait held constant from t = 0.

    Buehler tripod: stance through ``sweep_rad`` at ``sweep_rad / ts`` rad/s centred on
    ``offset_rad``, swing through ``2*pi - sweep_rad`` at ``(2*pi - sweep_rad) / (tc - ts)``.
    Wheel tripod: ``2*pi*fc`` rad/s. Swim: ``amplitude * cos(2*pi*fc*t + phase) + offset``.

    Parameters
    ----------
    t : array_like, shape (n,)
        Time in seconds.
    gait : Gait
    leg : int or str
        Leg index 0..5 or name.

    Returns
    -------
    ndarray, shape (n,)
        Walking angles unwrapped (monotonic); swim angles oscillate.
    """
    return angle_at_phase(np.asarray(t, dtype=np.float64) * gait.fc_hz, gait, leg)


class LegClock:
    """The gait clock of all six legs across gait changes, phase-continuous.

    The clock phase advances at the current gait's fc. On a switch the phase is kept, so
    gaits that share a pattern continue seamlessly; where the new pattern would put a leg
    elsewhere, the difference is blended out linearly over ``blend_s`` so no leg angle ever
    jumps.

    Parameters
    ----------
    gait : Gait
        Gait at ``t0_s``.
    t0_s : float
        Start time in seconds.
    blend_s : float
        Time over which a pattern change is blended in.
    """

    def __init__(self, gait: Gait, *, t0_s: float = 0.0, blend_s: float = 0.25) -> None:
        self.gait = gait
        self._t_switch = float(t0_s)
        self._phase_switch = 0.0
        self._blend_s = float(blend_s)
        self._delta = np.zeros(6)

    def phase(self, t_s: ArrayLike) -> NDArray[np.float64]:
        """Clock phase in cycles at times ``t_s`` (s) >= the last switch."""
        t = np.asarray(t_s, dtype=np.float64)
        result: NDArray[np.float64] = self._phase_switch + self.gait.fc_hz * (t - self._t_switch)
        return result

    def angles(self, t_s: ArrayLike) -> NDArray[np.float64]:
        """Leg angles, shape (n, 6) in rad, at times ``t_s`` (s), shape (n,)."""
        t = np.atleast_1d(np.asarray(t_s, dtype=np.float64))
        p = self.phase(t)
        out = np.empty((t.shape[0], 6))
        fade = np.clip(1.0 - (t - self._t_switch) / self._blend_s, 0.0, 1.0)
        for leg in range(6):
            out[:, leg] = angle_at_phase(p, self.gait, leg) + self._delta[leg] * fade
        return out

    def switch(self, gait: Gait, t_s: float) -> None:
        """Change to ``gait`` at time ``t_s`` (s) without a jump in any leg angle."""
        before = self.angles([t_s])[0]
        self._phase_switch = float(self.phase(t_s))
        self._t_switch = float(t_s)
        self.gait = gait
        self._delta = np.zeros(6)
        after = self.angles([t_s])[0]
        # Leg angles are physical angles mod 2*pi: drop whole turns and blend only the short
        # way round, so a flipper that starts swimming does not spin back through every turn.
        self._delta = wrap_angle(before - after)


def _speed_gait(setting: float, fc: float) -> Gait:
    return Gait(
        name=f"speed_{setting}", mode="walk", pattern="buehler_tripod", fc_hz=fc,
        description=f"thesis speed setting {setting} (fc {fc} Hz), Buehler tripod",
    )


def _catalogue() -> dict[str, Gait]:
    gaits: dict[str, Gait] = {}
    for s, fc in zip(SPEED_SETTINGS, SPEED_FC_HZ, strict=True):
        gaits[f"speed_{s}"] = _speed_gait(s, fc)
    # Table 5-1: one gait per terrain.
    for name, fc, terrain in (("A", 1.5175, "concrete"), ("B", 1.703, "grass"),
                              ("C", 1.8765, "dry_sand"), ("D", 2.05, "wet_sand")):
        gaits[name] = Gait(name=name, mode="walk", pattern="buehler_tripod", fc_hz=fc,
                           description=f"Table 5-1 gait {name} for {terrain}")
    for s, fc in zip(SPEED_SETTINGS, SPEED_FC_HZ, strict=True):
        gaits[f"wheel_{s}"] = Gait(
            name=f"wheel_{s}", mode="walk", pattern="wheel_tripod", fc_hz=fc,
            description=f"wheel-mode tripod at fc {fc} Hz (thesis sec. 4.2.3)",
        )
    gaits["swim"] = Gait(
        name="swim", mode="swim", pattern="swim", fc_hz=1.5, swim_amplitude_rad=0.6,
        swim_offset_rad=0.0, description="'middle-off' flipper swim gait (thesis sec. 4.1)",
    )
    gaits["swim_slow"] = Gait(
        name="swim_slow", mode="swim", pattern="swim", fc_hz=1.0, swim_amplitude_rad=0.45,
        swim_offset_rad=0.0, description="gentle 'middle-off' swim for surf and manoeuvring",
    )
    return gaits


CATALOGUE: dict[str, Gait] = _catalogue()
TERRAIN_GAITS: dict[str, str] = {"concrete": "A", "grass": "B", "dry_sand": "C", "wet_sand": "D"}


def get_gait(name: str) -> Gait:
    """A catalogue gait by name; ValueError listing the valid names otherwise."""
    try:
        return CATALOGUE[name]
    except KeyError:
        raise ValueError(f"unknown gait {name!r}; valid gaits: {sorted(CATALOGUE)}") from None
