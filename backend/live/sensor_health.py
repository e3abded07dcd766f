"""Which sensors have gone bad: non-finite readings for longer than one expected leg cycle.

The pipeline skips a frame with a NaN or an infinity in it (``pipeline/packets.py``), so a
sensor that stays non-finite keeps the open leg cycle from ever closing: no packet, no
estimate, no decision — the console's estimate would freeze without a word. The runtime
(``backend/live/runtime.py``) runs every frame through ``SensorHealth`` and tells the operator
(``/operator/event`` kinds ``sensor_failed`` / ``sensor_recovered``) and the state
(``StateMsg.failed_sensors``).

Times are the frames' own (source time, integer ns), so a replay at 20x real time judges a
cycle of the recording, and nothing here depends on how busy the machine is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pipeline.frames import SensorFrame
from pipeline.gaits import CATALOGUE, LEG_NAMES

_AXES = ("x", "y", "z")
SENSOR_NAMES: tuple[str, ...] = (
    *(f"leg_angle_rad[{leg}]" for leg in LEG_NAMES),
    *(f"motor_current_a[{leg}]" for leg in LEG_NAMES),
    *(f"accel_mps2[{a}]" for a in _AXES),
    *(f"gyro_radps[{a}]" for a in _AXES),
    "battery_v", "battery_a",
)
# Without a catalogue gait to ask (an imported log's own gait name): the slowest cycle.
DEFAULT_CYCLE_NS = int(max(g.period_s for g in CATALOGUE.values()) * 1e9)


def cycle_ns(gait: str) -> int:
    """One expected leg cycle of ``gait`` (ns): ``1 / fc`` from the catalogue."""
    g = CATALOGUE.get(gait)
    return int(g.period_s * 1e9) if g is not None else DEFAULT_CYCLE_NS


def _values(frame: SensorFrame) -> np.ndarray:
    """Every reading of a frame in ``SENSOR_NAMES`` order, shape (20,)."""
    return np.concatenate([
        np.asarray(frame.leg_angle_rad, dtype=np.float64).ravel(),
        np.asarray(frame.motor_current_a, dtype=np.float64).ravel(),
        np.asarray(frame.accel_mps2, dtype=np.float64).ravel(),
        np.asarray(frame.gyro_radps, dtype=np.float64).ravel(),
        [float(frame.battery_v), float(frame.battery_a)],
    ])


def _all_finite(frame: SensorFrame) -> bool:
    """True if every reading is finite, judged by their sum: NaN and infinities make it
    non-finite (inf - inf is NaN). A sum overflowing on huge finite values only sends the
    frame down the exact path. Python floats: cheaper than numpy on 20 values."""
    try:
        total = (sum(frame.leg_angle_rad.tolist()) + sum(frame.motor_current_a.tolist())
                 + sum(frame.accel_mps2.tolist()) + sum(frame.gyro_radps.tolist())
                 + float(frame.battery_v) + float(frame.battery_a))
    except (AttributeError, TypeError):  # not arrays of numbers: let the exact path judge
        return False
    return math.isfinite(total)


@dataclass(frozen=True, slots=True)
class SensorChange:
    """Sensors that just failed (``failed`` True) or recovered, at frame time ``t_ns``.

    ``bad_s`` is how long (s, frame time) the first of them had been non-finite; ``value`` is
    what it read (``"nan"``, ``"inf"``, ``"-inf"``) when it failed.
    """

    failed: bool
    sensors: tuple[str, ...]
    t_ns: int
    bad_s: float
    value: str | None = None


class SensorHealth:
    """Tracks, frame by frame, how long each sensor has read non-finite values.

    ``update`` returns at most two changes per frame: the sensors that have now been
    non-finite for at least one expected cycle (failed, reported once) and the failed ones
    that read finite values again (recovered). A sensor that is non-finite for less than a
    cycle is forgotten without a word (the pipeline drops that one cycle and says so).
    """

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Forget everything (a new source, a seek: frame time jumps)."""
        self._bad_since: dict[int, int] = {}  # sensor index -> t_ns of its first bad frame
        self._failed: set[int] = set()

    @property
    def failed(self) -> list[str]:
        """The sensors failed now, in ``SENSOR_NAMES`` order."""
        return [SENSOR_NAMES[i] for i in sorted(self._failed)]

    def update(self, frame: SensorFrame, cycle: int) -> list[SensorChange]:
        """Look at one frame; ``cycle`` is the expected leg cycle (ns) of the gait walked."""
        if not self._bad_since and _all_finite(frame):
            return []  # the usual frame: about a microsecond (bench/bench_sensor_health.py)
        values = _values(frame)
        finite = np.isfinite(values)
        if not self._bad_since and bool(finite.all()):
            return []
        t = int(frame.t_ns)
        changes: list[SensorChange] = []
        recovered = [i for i in self._bad_since if finite[i]]
        back = [i for i in recovered if i in self._failed]
        if back:
            since = min(self._bad_since[i] for i in back)
            changes.append(SensorChange(False, tuple(SENSOR_NAMES[i] for i in sorted(back)),
                                        t, (t - since) / 1e9))
        for i in recovered:
            del self._bad_since[i]
            self._failed.discard(i)
        newly: list[int] = []
        for i in np.flatnonzero(~finite).tolist():
            since = self._bad_since.setdefault(i, t)
            if t < since:  # frame time went backwards (a new run): count from here
                since = self._bad_since[i] = t
            if i not in self._failed and t - since >= cycle:
                newly.append(i)
        if newly:
            self._failed.update(newly)
            first = newly[0]
            v = float(values[first])
            changes.append(SensorChange(
                True, tuple(SENSOR_NAMES[i] for i in newly), t,
                (t - self._bad_since[first]) / 1e9,
                "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")))
        return changes
