"""``packet_terrains`` (a run's packets at once) gives what ``packet_terrain`` gives per packet."""

from __future__ import annotations

import numpy as np

from pipeline.learning import packet_terrain, packet_terrains
from pipeline.packets import Packet


def _packet(t0: int, t1: int) -> Packet:
    return Packet(t_start_ns=t0, t_end_ns=t1, cycle_index=0, gait="B",
                  data=np.zeros((13, 4)), usable=True, reason=None, n_frames=0)


def test_batch_matches_one_at_a_time_on_straddles_ties_and_empty_packets() -> None:
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.integers(5, 15, size=600)).astype(np.int64) * 1_000_000
    # Piecewise-constant terrain with short stretches so many packets straddle a boundary.
    names = ["sand", "grass", "rock", "mud"]
    terrains: list[str] = []
    while len(terrains) < t.size:
        terrains += [names[int(rng.integers(4))]] * int(rng.integers(1, 30))
    terrains = terrains[: t.size]
    packets = []
    for _ in range(400):
        a = int(rng.integers(-5, t.size + 5))
        b = a + int(rng.integers(-2, 25))
        lo, hi = (int(t[min(max(i, 0), t.size - 1)]) + off
                  for i, off in ((a, int(rng.integers(-3, 3)) * 1_000_000),
                                 (b, int(rng.integers(-3, 3)) * 1_000_000)))
        packets.append(_packet(lo, hi))
    # Exact ties (2 vs 2 frames) and packets before the first / after the last frame.
    packets += [_packet(int(t[0]) - 10**9, int(t[0]) - 1), _packet(int(t[-1]) + 1, int(t[-1]) + 9)]
    tie_terrains = ["rock", "rock", "mud", "mud"] + terrains[4:]
    for terr in (terrains, tie_terrains):
        expected = [packet_terrain(p, t, terr) for p in packets]
        assert packet_terrains(packets, t, terr) == expected
        assert any(e is None for e in expected) and any(e is not None for e in expected)
    assert packet_terrains([], t, terrains) == []
