"""Simulated walks cut into packets: the data every simulator-based experiment starts from.

One function turns (course, gait, seed, length) into packets with their true terrain, so
the experiments do not each repeat simulate -> Packetizer -> truth alignment.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from backend.sim.courses import Course
from backend.sim.simulate import simulate
from pipeline.packets import Packetizer, run_groups


@dataclass(frozen=True, slots=True)
class SimPackets:
    """Usable packets of one or more simulated walks.

    Attributes
    ----------
    data : ndarray, shape (n, 13, 30)
        Packet data (pipeline.packets layout).
    terrain : ndarray of str, shape (n,)
        True terrain under the robot at the middle of each packet's cycle.
    gait : ndarray of str, shape (n,)
    groups : ndarray of int, shape (n,)
        Run id: packets of one uninterrupted walk share it (no temporal difference across).
    t_mid_ns : ndarray of int64, shape (n,)
    """

    data: NDArray[np.float64]
    terrain: NDArray[np.str_]
    gait: NDArray[np.str_]
    groups: NDArray[np.int64]
    t_mid_ns: NDArray[np.int64]

    def __len__(self) -> int:
        return int(self.data.shape[0])

    @staticmethod
    def concat(parts: list[SimPackets]) -> SimPackets:
        """Concatenate walks; group ids are renumbered so walks stay separate runs."""
        groups, offset = [], 0
        for p in parts:
            groups.append(p.groups + offset)
            offset += int(p.groups.max()) + 1 if len(p) else 0
        return SimPackets(np.concatenate([p.data for p in parts]),
                          np.concatenate([p.terrain for p in parts]),
                          np.concatenate([p.gait for p in parts]),
                          np.concatenate(groups),
                          np.concatenate([p.t_mid_ns for p in parts]))


def walk_packets(course: Course | str, gait: str, *, seed: int, duration_s: float | None = None,
                 distance_m: float | None = None, leg_type: str = "rhex") -> SimPackets:
    """Simulate walking ``course`` with a fixed ``gait`` and cut the frames into packets.

    Parameters
    ----------
    course : Course or str
        A ``backend.sim.courses.Course`` or a built-in course name.
    gait : str
        Catalogue gait name.
    seed : int
    duration_s, distance_m : float, optional
        How long to walk (one of them; see ``backend.sim.simulate.simulate``).
    """

    run = simulate(course, gait, seed=seed, duration_s=duration_s, distance_m=distance_m,
                   leg_type=leg_type)
    frames = run.frames
    gaits = run.truth.gait.tolist()
    packets = [p for p in Packetizer().push_block(frames, gaits) if p.usable]
    if not packets:
        return SimPackets(np.empty((0, 13, 30)), np.empty(0, dtype=str),
                          np.empty(0, dtype=str), np.empty(0, dtype=np.int64),
                          np.empty(0, dtype=np.int64))
    t_mid = np.array([(p.t_start_ns + p.t_end_ns) // 2 for p in packets], dtype=np.int64)
    idx = np.clip(np.searchsorted(frames.t_ns, t_mid), 0, len(frames) - 1)
    terrain = run.truth.terrain[idx].astype(str)
    return SimPackets(np.stack([p.data for p in packets]), terrain,
                      np.array([p.gait for p in packets]), run_groups(packets), t_mid)
