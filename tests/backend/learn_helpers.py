"""Short simulated recordings for the unsupervised-training tests (written in tmp_path)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from backend.core.samples import Sample
from backend.recording.writer import Recorder
from backend.sim.courses import Course, get_course
from backend.sim.simulate import simulate

TERRAINS = ("concrete", "dry_sand")


def record_walk(path: Path, gait: str | list[tuple[float, str]], *, seed: int,
                n_patches: int = 8, terrains: tuple[str, ...] = TERRAINS, truth: bool = True,
                metadata: dict[str, object] | None = None, battery: bool = True
                ) -> tuple[Path, Course]:
    """A patchwork walk with one gait (or a schedule of (t_s, gait) switches), recorded like
    a live run (sensors, truth optional).

    Without ``truth`` the file looks like a real robot's log: no /robot/truth at all; without
    ``battery`` its voltage and current read 0, as an import of a log without them.
    """
    course = get_course("patchwork", seed=seed, transition_cycles=15, n_patches=n_patches,
                        terrains=terrains)
    run = simulate(course, gait, seed=seed, distance_m=course.length_m)
    meta = {"course": "patchwork", "seed": seed, **(metadata or {})}
    with Recorder(path, metadata=meta) as rec:
        for i in range(len(run.frames)):
            frame = run.frames.frame(i)
            if not battery:
                frame = dataclasses.replace(frame, battery_v=0.0, battery_a=0.0)
            rec.record_sample(Sample(frame,
                                     run.truth.truth(i) if truth else None,
                                     str(run.truth.gait[i])))
    return path, course
