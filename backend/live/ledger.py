"""The per-frame messages of a run (sensors, truth, power) and its energy and distance.

One place for what the console runtime (``backend/live/runtime.py``) and a headless run
(``backend/live/headless.py``) write for every frame, so a live recording and a
``gaitwise simulate`` recording carry the same /power bookkeeping.
"""

from __future__ import annotations

import math
from typing import Any

from pydantic import BaseModel

from backend.core.schemas import PowerMsg, sensors_msg, truth_msg

# A longer gap between frames (a pause, a stall, a seek) adds no more than this much time to
# the energy and distance integrals: the robot was not walking through it.
MAX_GAP_S = 0.5


class RunLedger:
    """Energy (J) and distance (m) of a run, integrated frame by frame.

    Attributes
    ----------
    energy_j : float
        Battery energy so far, sum of ``battery_v * battery_a * dt`` (J).
    distance_m : float
        Distance so far from the ground-truth speed, sum of ``|speed_mps| * dt`` (m); stays 0
        for a source without truth.
    """

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Start a new run: totals back to zero."""
        self.energy_j = 0.0
        self.distance_m = 0.0
        self._last_t_ns: int | None = None

    def gap(self) -> None:
        """The next frame does not follow the last one (a seek): it adds no time."""
        self._last_t_ns = None

    @property
    def energy_per_metre_j(self) -> float | None:
        """Energy per metre (J/m), None until the robot has moved 0.1 m."""
        return self.energy_j / self.distance_m if self.distance_m > 0.1 else None

    def messages(self, frame: Any, truth: Any, gait: Any) -> list[tuple[str, BaseModel]]:
        """Account for one frame and return its (topic, message) pairs.

        Parameters
        ----------
        frame : SensorFrame
            The frame (``t_ns`` integer ns, battery V and A).
        truth : Truth or None
            Its ground truth (sim and recorded sim runs), else None.
        gait : Gait or str
            The gait the frame was walked with.

        Returns
        -------
        list of (str, BaseModel)
            /robot/sensors, /robot/truth (when ``truth`` is given) and /power, in that order.
        """
        t = int(frame.t_ns)
        last, self._last_t_ns = self._last_t_ns, t
        dt_s = 0.0 if last is None else min(max(0.0, (t - last) / 1e9), MAX_GAP_S)
        out: list[tuple[str, BaseModel]] = [("/robot/sensors", sensors_msg(frame, gait))]
        if truth is not None:
            out.append(("/robot/truth", truth_msg(truth)))
            self.distance_m += abs(float(truth.speed_mps)) * dt_s
        battery_v, battery_a = float(frame.battery_v), float(frame.battery_a)
        power_w = battery_v * battery_a
        if math.isfinite(power_w):  # a battery dropout: no energy for that frame, not NaN
            self.energy_j += power_w * dt_s
        out.append(("/power", PowerMsg(
            t_ns=t, battery_v=battery_v, battery_a=battery_a, power_w=power_w,
            energy_j=self.energy_j, distance_m=self.distance_m,
            energy_per_metre_j=self.energy_per_metre_j)))
        return out
