"""What-if replay: a recording's sensors through another pipeline configuration.

``replay_pipeline`` runs a recording's /robot/sensors, with the gait each frame was walked
with, through an engine in batch (``step_block`` in one-minute blocks, with progress).
``compare`` lines up two runs' terrain estimates and gait decisions on the frame clock and
reports every stretch where they differ, with times, and what the differences are worth.

Time and energy method (documented because it is an estimate, not a re-simulation): the run
is cut into stretches where terrain, recorded gait and alternative gait are all constant.
The terrain of a stretch is the ground truth when the recording has /robot/truth, else the
recorded terrain estimate. For each stretch the recorded robot covered
``d = v(g_rec, terrain) * dt`` metres (speed from the utility table, ``pipeline.adapt.
UtilityTable``: the simulator calibration of facts.json). The alternative would have needed
``d / v(g_alt, terrain)`` seconds and ``d * e(g_alt, terrain)`` joules for the same metres,
against ``dt`` and ``d * e(g_rec, terrain)`` for the recorded gait; the sums over stretches
give the time and energy differences (energies are summed over the stretches the table can
price). Stretches where both gaits are equal cost the same on both sides; stretches where they
differ and the table cannot price (swim gaits, surf, water, a gait unknown to the
catalogue) are left out and their total duration is reported as ``not_estimated_s``;
stretches where both run the same gait and the table has no price (a swim gait, surf or
water, an unnamed "terrain N" cluster) count in both times but in neither energy, and their
duration is ``unpriced_s``, so the energies say how much of the run they cover. The
alternative's decisions are taken on the recorded frames (the robot cannot re-walk the
course), so a decision's later consequences on what the sensors would have shown are not
modelled.
"""

from __future__ import annotations

import tomllib
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from backend.recording.reader import Recording, SensorTrack
from backend.replay.rewind import step_frames
from pipeline.adapt import UtilityTable
from pipeline.config import PipelineConfig, default_gait_map
from pipeline.events import GaitDecision, TerrainEstimate
from pipeline.gaits import CATALOGUE

BLOCK_FRAMES = 3000  # one minute of frames per step_block call (progress granularity)


@dataclass(frozen=True)
class Timeline:
    """A step function: ``values[i]`` holds from ``t_ns[i]`` until the next change."""

    t_ns: list[int]
    values: list[str]

    def on(self, grid_ns: NDArray[np.int64], initial: str) -> NDArray[np.str_]:
        """Value at every grid time (``initial`` before the first change)."""
        if not self.t_ns:
            return np.full(len(grid_ns), initial, dtype=object)
        idx = np.searchsorted(np.asarray(self.t_ns, dtype=np.int64), grid_ns, side="right") - 1
        vals = np.asarray([initial, *self.values], dtype=object)
        return vals[idx + 1]  # type: ignore[no-any-return]


@dataclass(frozen=True)
class PipelineRun:
    """Terrain estimates and gait decisions of one run (recorded or replayed)."""

    terrain: Timeline
    gait: Timeline
    switches: int

    @classmethod
    def from_events(cls, events: Sequence[Any]) -> PipelineRun:
        terr = [e for e in events if isinstance(e, TerrainEstimate)]
        dec = [e for e in events if isinstance(e, GaitDecision)]
        return cls(Timeline([e.t_ns for e in terr], [e.terrain for e in terr]),
                   Timeline([e.t_ns for e in dec], [e.chosen_gait for e in dec]),
                   sum(bool(e.switched) for e in dec))

    @classmethod
    def from_recording(cls, rec: Recording) -> PipelineRun:
        terr = rec.messages("/pipeline/terrain")
        dec = rec.messages("/pipeline/gait")
        return cls(Timeline([m["t_ns"] for m in terr], [m["terrain"] for m in terr]),
                   Timeline([m["t_ns"] for m in dec], [m["chosen_gait"] for m in dec]),
                   sum(bool(m["switched"]) for m in dec))


@dataclass
class Difference:
    """A stretch [start_s, end_s) where the two runs disagree (s since the first frame)."""

    start_s: float
    end_s: float
    recorded: str
    alternative: str


@dataclass
class WhatIfReport:
    """What the alternative configuration would have done differently, and what it is worth."""

    duration_s: float
    frames: int
    terrain_differences: list[Difference] = field(default_factory=list)
    gait_differences: list[Difference] = field(default_factory=list)
    recorded_switches: int = 0
    alternative_switches: int = 0
    terrain_basis: str = "truth"
    recorded_time_s: float = 0.0
    alternative_time_s: float = 0.0
    recorded_energy_j: float = 0.0
    alternative_energy_j: float = 0.0
    not_estimated_s: float = 0.0
    unpriced_s: float = 0.0
    notes: list[str] = field(default_factory=list)

    @property
    def time_difference_s(self) -> float:
        """Alternative minus recorded (s): negative means the alternative is faster."""
        return self.alternative_time_s - self.recorded_time_s

    @property
    def energy_difference_j(self) -> float:
        """Alternative minus recorded (J): negative means the alternative saves energy."""
        return self.alternative_energy_j - self.recorded_energy_j

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["time_difference_s"] = self.time_difference_s
        d["energy_difference_j"] = self.energy_difference_j
        return d


def replay_pipeline(track: SensorTrack, engine: Any, *,
                    progress: Callable[[int, int], None] | None = None) -> list[Any]:
    """Every event ``engine`` emits on the recorded frames (walked gaits as recorded).

    Parameters
    ----------
    track : SensorTrack
        n frames and their gaits.
    engine : GaitAdaptation-like
        ``step_block(block, gaits)`` (or ``step(frame, gait)``); reset before use.
    progress : callable(done, total), optional
        Called after every block of frames.
    """
    n = len(track)
    events: list[Any] = []
    for start in range(0, n, BLOCK_FRAMES):
        stop = min(n, start + BLOCK_FRAMES)
        events.extend(step_frames(engine, track, start, stop))
        if progress is not None:
            progress(stop, n)
    return events


def _differences(grid_s: NDArray[np.float64], a: NDArray[Any], b: NDArray[Any],
                 end_s: float) -> list[Difference]:
    """Maximal runs of frames where ``a != b``, as time stretches."""
    diff = a != b
    out: list[Difference] = []
    i, n = 0, len(diff)
    while i < n:
        if not diff[i]:
            i += 1
            continue
        j = i
        while j + 1 < n and diff[j + 1] and a[j + 1] == a[i] and b[j + 1] == b[i]:
            j += 1
        stop = grid_s[j + 1] if j + 1 < n else end_s
        out.append(Difference(float(grid_s[i]), float(stop), str(a[i]), str(b[i])))
        i = j + 1
    return out


def _price(gait: str, terrain: str, table: UtilityTable) -> tuple[float, float] | None:
    g = CATALOGUE.get(gait)
    if g is None or g.mode != "walk":
        return None
    v, e = table.speed(g, terrain), table.energy(g, terrain)
    return None if v is None or e is None or v <= 0 else (v, e)


def compare(track: SensorTrack, recorded: PipelineRun, alternative: PipelineRun, *,
            truth_terrain: Timeline | None = None,
            table: UtilityTable | None = None) -> WhatIfReport:
    """Where ``alternative`` differs from ``recorded``, and the time and energy difference.

    Parameters
    ----------
    track : SensorTrack
        The frames both runs saw (their clock is the comparison grid).
    recorded, alternative : PipelineRun
    truth_terrain : Timeline, optional
        Ground-truth terrain; without it the recorded estimates price the stretches.
    table : UtilityTable, optional
        Speed and J/m per terrain x fc (default: the facts.json calibration).
    """
    table = table or UtilityTable()
    t = track.block.t_ns
    n = len(t)
    t0 = int(t[0])
    grid_s = (t - t0) / 1e9
    period_s = float(np.median(np.diff(t)) / 1e9) if n > 1 else 0.02
    end_s = float(grid_s[-1] + period_s)
    walked = np.asarray(track.gaits, dtype=object)
    first_gait = str(walked[0])
    rec_gait = recorded.gait.on(t, first_gait)
    alt_gait = alternative.gait.on(t, first_gait)
    rec_terr = recorded.terrain.on(t, "none yet")
    alt_terr = alternative.terrain.on(t, "none yet")
    report = WhatIfReport(duration_s=end_s, frames=n,
                          recorded_switches=recorded.switches,
                          alternative_switches=alternative.switches)
    report.terrain_differences = _differences(grid_s, rec_terr, alt_terr, end_s)
    report.gait_differences = _differences(grid_s, rec_gait, alt_gait, end_s)
    if truth_terrain is not None and truth_terrain.t_ns:
        terrain = truth_terrain.on(t, truth_terrain.values[0])
    else:
        terrain, report.terrain_basis = rec_terr, "recorded estimates"
    # Price the walked gait for the recorded side: that is what the robot really did.
    dt = np.diff(np.append(grid_s, end_s))
    cache: dict[tuple[str, str], tuple[float, float] | None] = {}
    # Without any decision of its own the alternative walks what was walked.
    alt_walk = alt_gait if alternative.gait.t_ns else walked
    for i in range(n):
        g_r, g_a, ter = str(walked[i]), str(alt_walk[i]), str(terrain[i])
        pr = cache.setdefault((g_r, ter), _price(g_r, ter, table))
        if g_r == g_a:
            report.recorded_time_s += dt[i]
            report.alternative_time_s += dt[i]
            if pr is not None:
                e = pr[0] * dt[i] * pr[1]
                report.recorded_energy_j += e
                report.alternative_energy_j += e
            else:
                report.unpriced_s += dt[i]
            continue
        pa = cache.setdefault((g_a, ter), _price(g_a, ter, table))
        if pr is None or pa is None:
            report.not_estimated_s += dt[i]
            continue
        d = pr[0] * dt[i]
        report.recorded_time_s += dt[i]
        report.alternative_time_s += d / pa[0]
        report.recorded_energy_j += d * pr[1]
        report.alternative_energy_j += d * pa[1]
    return report


# --- configuration and engines ---------------------------------------------------------------

def load_config_file(path: str | Any) -> dict[str, Any]:
    """The pipeline table of a TOML file: its ``[pipeline]`` table, or the whole document."""

    p = Path(path)
    if not p.is_file():
        raise ValueError(f"config file {p} does not exist; give a TOML file with PipelineConfig "
                         "fields (e.g. strategy = \"max_appearance\", dps = 5)")
    try:
        doc = tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"config file {p} is not valid TOML: {exc}") from None
    table = doc.get("pipeline", doc)
    if not isinstance(table, dict):
        raise ValueError(f"[pipeline] in {p} must be a table of PipelineConfig fields")
    return table


def recorded_config(metadata: dict[str, Any]) -> tuple[Any, str | None]:
    """The PipelineConfig a recording was made with, and a note when it had to be guessed."""

    cfg = metadata.get("config")
    if isinstance(cfg, dict):
        table = cfg.get("pipeline", cfg)
        names = set(PipelineConfig.__dataclass_fields__)
        if isinstance(table, dict) and table and set(table) <= names:
            return PipelineConfig.from_dict(table), None
    return PipelineConfig(), "the recording does not state its pipeline config: defaults assumed"


def with_overrides(base: Any, overrides: dict[str, Any]) -> Any:
    """``base`` (a PipelineConfig) with the given fields replaced (gait_map merged).

    A base that walks its utility's default map gets the new utility's default map when
    the overrides change the utility (or the trade-off weight) and say nothing of the map:
    "replay with utility = energy" should walk the energy map, not Table 5-1.
    """

    merged = {**base.to_dict(), **overrides}
    if "gait_map" in overrides:
        merged["gait_map"] = {**base.gait_map, **dict(overrides["gait_map"])}
    elif (merged.get("utility"), merged.get("tradeoff_weight")) != (
            base.utility, base.tradeoff_weight) and base.gait_map == default_gait_map(
            base.utility, base.tradeoff_weight):
        merged["gait_map"] = {}
    return PipelineConfig.from_dict(merged)


def config_changes(a: Any, b: Any) -> dict[str, tuple[Any, Any]]:
    """Fields that differ between two configs: name -> (a's value, b's value)."""
    da, db = a.to_dict(), b.to_dict()
    return {k: (da[k], db.get(k)) for k in da if da[k] != db.get(k)}
