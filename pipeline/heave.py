"""Wave rhythm in the surf: the body's heave and the next wave trough.

In the surf the thesis's operators timed walk <-> swim switches by hand to the waves. The
console shows the heave and can arm a switch for the next trough (``Control.arm_wave_switch``);
``HeaveTracker`` finds the troughs. It uses the simulator's ground-truth heave when the source
has it; otherwise it estimates heave from the vertical accelerometer: gravity removed with a
slow running mean, the 0.05–0.5 Hz wave band kept (leg strides at 1–3 Hz are filtered out),
then integrated twice with leaky integrators so drift cannot build up.

A trough is a local minimum of the (smoothed) heave that lies clearly below the running mean —
more than a quarter of the running amplitude, and the amplitude above ``min_amplitude_m`` so
flat ground never "finds" waves — and at least ``refractory_s`` after the previous trough.
"""

from __future__ import annotations

import math


class HeaveTracker:
    """Streaming heave estimate and trough detector (one ``update`` per frame).

    Parameters
    ----------
    min_amplitude_m : float
        Running heave amplitude below which no trough is reported (calm water, land).
    refractory_s : float
        Minimum time between two troughs (waves are several seconds apart).
    """

    def __init__(self, *, min_amplitude_m: float = 0.02, min_estimated_amplitude_m: float = 0.1,
                 warmup_s: float = 15.0, refractory_s: float = 2.0) -> None:
        self.min_amplitude_m = min_amplitude_m
        self.min_estimated_amplitude_m = min_estimated_amplitude_m
        self.warmup_ns = int(warmup_s * 1e9)
        self.refractory_ns = int(refractory_s * 1e9)
        self.reset()

    def reset(self) -> None:
        self._t_ns: int | None = None
        self._t0_ns: int | None = None
        self._g = 9.81
        self._a1 = self._a2 = 0.0
        self._v = 0.0
        self._h_est = 0.0
        self._smooth: float | None = None
        self._prev: float | None = None
        self._falling = False
        self._mean = 0.0
        self._amp = 0.0
        self._last_trough_ns: int | None = None
        self.heave_m: float | None = None
        self.troughs = 0

    def update(self, t_ns: int, accel_z_mps2: float, truth_heave_m: float | None = None) -> bool:
        """Feed one frame; True when this frame is a wave trough.

        Parameters
        ----------
        t_ns : int
            Frame time, ns.
        accel_z_mps2 : float
            Body-frame vertical acceleration including gravity, m/s^2.
        truth_heave_m : float or None
            Ground-truth heave (simulator) in m; preferred when given.
        """
        dt = 0.02 if self._t_ns is None else min(max((t_ns - self._t_ns) / 1e9, 1e-4), 0.5)
        self._t_ns = t_ns
        if self._t0_ns is None:
            self._t0_ns = t_ns
        if truth_heave_m is not None and math.isfinite(truth_heave_m):
            heave = float(truth_heave_m)
            min_amp, ready = self.min_amplitude_m, True
        elif math.isfinite(accel_z_mps2):
            heave = self._estimate(float(accel_z_mps2), dt)
            # The estimate's filters need a while to settle; waves here are ~1 m (facts.json).
            min_amp = self.min_estimated_amplitude_m
            ready = t_ns - self._t0_ns >= self.warmup_ns
        else:
            return False
        # Smooth away stride-frequency ripple (tau 0.25 s), then track mean and amplitude.
        if self._smooth is None:
            self._smooth = heave
        else:
            self._smooth += (heave - self._smooth) * min(1.0, dt / 0.25)
        h = self._smooth
        self.heave_m = h
        k = min(1.0, dt / 8.0)
        self._mean += (h - self._mean) * k
        self._amp += (abs(h - self._mean) - self._amp) * k
        trough = False
        if self._prev is not None:
            rising = h > self._prev
            if rising and self._falling:
                trough = (
                    ready and self._amp >= min_amp
                    and self._prev < self._mean - 0.25 * self._amp
                    and (self._last_trough_ns is None
                         or t_ns - self._last_trough_ns >= self.refractory_ns)
                )
            if h != self._prev:
                self._falling = not rising
        self._prev = h
        if trough:
            self._last_trough_ns = t_ns
            self.troughs += 1
        return trough

    def _estimate(self, accel_z: float, dt: float) -> float:
        self._g += (accel_z - self._g) * min(1.0, dt / 20.0)
        a = accel_z - self._g
        # Two cascaded first-order low-passes at 0.5 Hz drop the stride frequencies.
        k = min(1.0, dt * 2 * math.pi * 0.5)
        self._a1 += (a - self._a1) * k
        self._a2 += (self._a1 - self._a2) * k
        # Leaky integration (tau 4 s): a high-pass at ~0.04 Hz, so bias cannot drift away;
        # its phase lead at wave periods roughly cancels the low-passes' lag.
        leak = dt / 4.0
        self._v += self._a2 * dt - self._v * leak
        self._h_est += self._v * dt - self._h_est * leak
        return self._h_est
