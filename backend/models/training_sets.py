"""Training sets: labelled walks the per-gait classifiers learn from.

- ``simulated_training_runs``: walks on changing terrain (patchwork courses of the thesis's
  four terrains, and a walk into the sea) for each walking gait of Table 5-1, plus a swim
  from deep water up the beach for the swim gait.
- ``recording_runs``: the same from recorded runs with ground truth.

A run is ``(FrameBlock, gait per frame, terrain per frame)``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from backend.recording.reader import SENSORS, TRUTH, Recording
from backend.sim.courses import Course, get_course
from backend.sim.simulate import simulate
from pipeline.frames import FrameBlock
from pipeline.gaits import LEG_NAMES
from pipeline.packets import SENSOR_NAMES

WALK_GAITS: tuple[str, ...] = ("A", "B", "C", "D")
LAND_TERRAINS: tuple[str, ...] = ("concrete", "grass", "dry_sand", "wet_sand")
# Patches of 15 leg cycles, as the classification experiments use: long enough for the
# time-dependent cost to see each terrain, short enough for every terrain to recur.
PATCH_CYCLES = 15.0
PATCHES_PER_WALK = 36
SWIM_ASHORE_S = 90.0
# Walking into the sea: without it the walking classifiers cannot name surf or water, so
# the robot would never switch to swimming (on the beach course it then wades for minutes).
WADE_IN_S = 40.0
Run = tuple[FrameBlock, Sequence[str], Sequence[str]]
ProgressCallback = Callable[[float, str], None]


def simulated_training_runs(
    *,
    seed: int = 0,
    gaits: Sequence[str] | None = None,
    n_patches: int | None = None,
    terrains: Sequence[str] = LAND_TERRAINS,
    swim: bool = True,
    wade: bool = True,
    leg_type: str = "rhex",
    progress: ProgressCallback | None = None,
) -> list[Run]:
    """Labelled simulated walks: per walking gait a patchwork walk and a walk into the sea;
    and a swim ashore.

    Parameters
    ----------
    seed : int
        Base seed; run i uses ``seed + i`` for the course and the simulator.
    gaits : sequence of str, optional
        Walking gaits to train (default ``WALK_GAITS``: Table 5-1's A..D).
    n_patches : int, optional
        Patches per patchwork course, each ``PATCH_CYCLES`` leg cycles (default
        ``PATCHES_PER_WALK``).
    terrains : sequence of str
        Terrains of the patchwork courses.
    swim : bool
        Also swim from deep water through the surf onto wet sand, for the swim classifier
        (classes water, surf, wet sand) that tells the robot when it is ashore.
    wade : bool
        Per walking gait, also walk from wet sand through the surf into deep water
        (``WADE_IN_S`` seconds), so the walking classifiers know surf and water.

    Returns
    -------
    list of (FrameBlock, gaits per frame, terrain per frame)
    """
    gaits = tuple(WALK_GAITS if gaits is None else gaits)
    n_patches = PATCHES_PER_WALK if n_patches is None else n_patches
    runs: list[Run] = []
    total = len(gaits) + (1 if swim else 0)
    sea = Course(name="wade-in", patches=(("wet_sand", 3.0), ("surf", 6.0), ("water", 30.0)))
    for i, gait in enumerate(gaits):
        course = get_course(
            "patchwork",
            seed=seed + i,
            transition_cycles=PATCH_CYCLES,
            n_patches=n_patches,
            terrains=tuple(terrains),
        )
        run = simulate(course, gait, seed=seed + i, distance_m=course.length_m, leg_type=leg_type)
        runs.append((run.frames, run.truth.gait.tolist(), run.truth.terrain.tolist()))
        if wade:
            # Its own run (no temporal difference across runs), with its own seed.
            run = simulate(sea, gait, seed=seed + 1000 + i, duration_s=WADE_IN_S, leg_type=leg_type)
            runs.append((run.frames, run.truth.gait.tolist(), run.truth.terrain.tolist()))
        if progress is not None:
            progress((i + 1) / total, f"simulated {gait} on {course.name}")
    if swim:
        ashore = Course(name="ashore", patches=(("water", 8.0), ("surf", 6.0), ("wet_sand", 30.0)))
        run = simulate(
            ashore, "swim", seed=seed + len(gaits), duration_s=SWIM_ASHORE_S, leg_type=leg_type
        )
        runs.append((run.frames, run.truth.gait.tolist(), run.truth.terrain.tolist()))
        if progress is not None:
            progress(1.0, "simulated swim ashore")
    return runs


def recording_runs(paths: Sequence[Path | str]) -> list[Run]:
    """Labelled runs from recordings (``backend.recording``); each needs ground truth."""
    runs: list[Run] = []
    for path in paths:
        rec = Recording.open(path, topics={SENSORS, TRUTH})
        track = rec.sensors()
        truth = rec.messages(TRUTH)
        if not truth:
            raise ValueError(
                f"recording {path} has no ground truth ({TRUTH}); training names the "
                "clusters from true terrain labels, so use simulated runs or labelled data"
            )
        t_truth = np.array([int(m["t_ns"]) for m in truth], dtype=np.int64)
        names = [str(m["terrain"]) for m in truth]
        # The truth sample at or before each frame (truth travels beside every frame).
        idx = np.clip(
            np.searchsorted(t_truth, track.block.t_ns, side="right") - 1, 0, len(names) - 1
        )
        runs.append((track.block, track.gaits, [names[i] for i in idx]))
    return runs


@dataclass(frozen=True)
class LoggedRun:
    """One recording as unlabelled training data.

    Attributes
    ----------
    path : Path
    block : FrameBlock, n frames
    gaits : list of str, length n
    terrain : list of str (n,) or None
        Ground truth per frame when the recording has /robot/truth; used only to score.
    speed_mps : ndarray (n,) or None
        Ground speed per frame: the simulator's /robot/truth speed, the only source read so
        far (a real robot's odometry is not), for the measured terrain properties.
    profile : dict
        The robot profile the recording was made with (``robot_profile``).
    """

    path: Path
    block: FrameBlock
    gaits: list[str]
    terrain: list[str] | None
    speed_mps: np.ndarray | None
    profile: dict[str, Any]

    @property
    def t0_ns(self) -> int:
        return int(self.block.t_ns[0])

    @property
    def duration_s(self) -> float:
        return float(self.block.t_ns[-1] - self.block.t_ns[0]) / 1e9


def robot_profile(metadata: dict[str, Any] | None = None) -> dict[str, Any]:
    """The sensors and joint names a recording (or a model) was made with.

    A model trained on one profile cannot classify packets of another (its matrices are
    laid out by sensor row); ``backend.models.store.load_bank`` compares them. Recordings
    name their joints in the metadata when imported from ROS 2 (``joint_names``); the
    simulator's and gaitwise's own are ``pipeline.gaits.LEG_NAMES``. The sensors are the
    packet rows (``SENSOR_NAMES``) the robot logs: a CSV import names the ones its column
    map gives (``sensors``; an IMU-only log has no leg angle or currents, 0 in every frame);
    without the key, all 13 (the simulator's, a ROS 2 bag's, the live link's), except for a
    CSV import made before imports wrote the key: its sensors are not known, so the profile
    has no ``sensors`` and is compared on joint names only (``profiles_agree``); so is one
    whose ``sensors`` is None (the console's recording of a replay of such an import).
    """
    meta = metadata if isinstance(metadata, dict) else {}
    # A recording is untrusted input: joint names that are not a list (``5``, a string) are
    # read as not given, the simulator's, rather than raised on (the runtime reads this on
    # every source switch, and a model check on every replay load).
    joints = meta.get("joint_names")
    if not isinstance(joints, list) or not joints:
        joints = list(LEG_NAMES)
    logged = meta.get("sensors", ...)
    profile: dict[str, Any] = {"joint_names": [str(j) for j in joints]}
    if isinstance(logged, list):  # what the log has, even none of the 13
        profile["sensors"] = [s for s in SENSOR_NAMES if s in logged]
    elif logged is ... and meta.get("source") != "csv":
        profile["sensors"] = list(SENSOR_NAMES)
    return profile


def profiles_agree(a: dict[str, Any], b: dict[str, Any]) -> str | None:
    """None if two robot profiles agree, else what differs ("sensors" or "joint names"); a
    key one of them lacks (sensors not known) is not compared."""
    for key, what in (("sensors", "sensors"), ("joint_names", "joint names")):
        if key in a and key in b and list(a[key]) != list(b[key]):
            return what
    return None


def common_profile(profiles: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The profile of recordings that agree (``profiles_agree`` pairwise): the first one's,
    with the sensors of the first that knows them."""
    out = dict(profiles[0])
    for p in profiles[1:]:
        if "sensors" in p and "sensors" not in out:
            out["sensors"] = list(p["sensors"])
    return out


def logged_runs(paths: Sequence[Path | str]) -> list[LoggedRun]:
    """Recordings as unlabelled runs (ground truth kept apart, for scoring only)."""
    runs: list[LoggedRun] = []
    for path in paths:
        rec = Recording.open(path, topics={SENSORS, TRUTH})
        track = rec.sensors()
        # only the three columns scoring reads, a chunk of messages at a time (the decoded
        # dicts of an hour's truth are ~0.5 KB a frame)
        times: list[int] = []
        names: list[str] = []
        speed_list: list[float] = []
        for _, rows in rec.chunks(TRUTH):
            times += [int(m["t_ns"]) for m in rows]
            names += [str(m["terrain"]) for m in rows]
            speed_list += [float(m.get("speed_mps", np.nan)) for m in rows]
        terrain: list[str] | None = None
        speed: np.ndarray | None = None
        if times:
            t_truth = np.array(times, dtype=np.int64)
            idx = np.clip(np.searchsorted(t_truth, track.block.t_ns, side="right") - 1, 0,
                          len(times) - 1)
            terrain = [names[i] for i in idx]
            speed = np.abs(np.array(speed_list)[idx])
        runs.append(LoggedRun(path=Path(path), block=track.block, gaits=list(track.gaits),
                              terrain=terrain, speed_mps=speed,
                              profile=robot_profile(rec.metadata)))
    return runs
