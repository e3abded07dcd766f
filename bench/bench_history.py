"""What GET /api/v1/history keeps: the memory of 600 s of /ws messages in ``HistoryRing``.

A simulated beach run (600 s of frames, the real pipeline with the default model, adaptive)
feeds every pipeline event and a state per state period into the ring on a clock that follows
the run's time (the ring is wall-clocked; here the run's time stands in for it). Measured: the
text kept (bytes) and the messages kept for the full 600 s, and the ring's time per message.
Baseline in the same run: the same stream with the state kept at the state rate (20 Hz, no
decimation), what a ring of the plain /ws stream would hold. Both rings here get 32 MiB, so
the baseline is not clipped; the shipped ring's ``HISTORY_MAX_BYTES`` must exceed the first
row (it is allocated up front whatever it holds).
"""

from __future__ import annotations

import time

from backend.core.schemas import from_event
from backend.core.settings import Settings
from backend.live.history import HistoryRing
from backend.live.runtime import Runtime
from backend.models.engines import default_engine
from backend.sources.sim import SimSource

RUN_S = 600.0


def _feed(ring: HistoryRing, clock: list[int], state_every_ns: int) -> tuple[int, float]:
    settings = Settings(record=False, viser=False, rerun=False)
    engine = default_engine(settings)
    source = SimSource("beach", "A", seed=0, realtime=False, duration_s=RUN_S)
    state = Runtime(settings, source, engine=engine, token="x").state()
    messages, spent, next_state = 0, 0.0, 0
    for sample in source:
        t = int(sample.frame.t_ns)
        clock[0] = t
        events = engine.step(sample.frame, sample.gait.name if hasattr(sample.gait, "name")
                             else sample.gait)
        t0 = time.perf_counter()
        for event in events:
            topic, msg = from_event(event)
            ring.handle(topic, msg, t)
            messages += 1
        if t >= next_state:
            ring.handle("state", state, t)
            messages += 1
            next_state = t + state_every_ns
        spent += time.perf_counter() - t0
    return messages, spent


def main(argv: list[str] | None = None) -> None:
    rows = []
    for label, every_s in (("ring, state at 2 Hz (shipped)", 0.5),
                           ("baseline: state at 20 Hz, undecimated", 0.05)):
        clock = [0]
        # Bounds large enough for the undecimated baseline too (the shipped ring's 6 MiB
        # would clip it), so both rows show the whole 600 s.
        ring = HistoryRing(keep_s=RUN_S + 1, state_every_s=every_s, clock=lambda c=clock: c[0],
                           max_bytes=32 * 1024 * 1024, max_messages=50_000)
        n, spent = _feed(ring, clock, 50_000_000)
        rows.append((label, ring.bytes_kept, len(ring), spent / max(n, 1) * 1e6))
    base = rows[1][1]
    print(f"{'600 s of history':<40} {'bytes kept':>12} {'messages':>9} {'us/msg':>8} "
          f"{'x baseline':>10}")
    for label, kept, count, us in rows:
        print(f"{label:<40} {kept:>12,} {count:>9,} {us:>8.1f} {kept / base:>10.2f}")


if __name__ == "__main__":
    main()
