"""ReplaySource: pacing, pause, seek, speed, loop, bad input; PipelineRewinder's state."""

from __future__ import annotations

import hashlib
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from runtime_doubles import SAMPLE_GAITS, SAMPLE_RUN, TruthBank

from backend.core.schemas import PowerMsg
from backend.recording import MissingChannelError, NotMcapError, Recorder, UnfinishedRecordingError
from backend.recording.synthetic import synthetic_samples, write_run
from backend.replay.rewind import PipelineRewinder
from backend.sources.base import SensorSource
from backend.sources.replay import ReplaySource
from pipeline.gaits import get_gait


@pytest.fixture
def run_file(tmp_path: Path) -> Path:
    path = tmp_path / "run.mcap"
    write_run(path, n=200)
    return path


class FakeTimeReplay(ReplaySource):
    """Pacing against a fake clock: waiting advances it instead of sleeping."""

    def __init__(self, *args: Any, **kw: Any) -> None:
        self.now = 100.0
        super().__init__(*args, clock=lambda: self.now, **kw)

    def _wait(self, timeout_s: float) -> bool:
        self.now += timeout_s
        return False


def test_as_fast_as_possible_yields_every_recorded_frame(run_file: Path) -> None:
    samples = synthetic_samples(200)
    with ReplaySource(run_file, speed=None) as src:
        assert isinstance(src, SensorSource)
        got = list(src)
    assert [s.frame.t_ns for s in got] == [s.frame.t_ns for s in samples]
    np.testing.assert_array_equal(got[57].frame.motor_current_a, samples[57].frame.motor_current_a)
    assert got[150].truth == samples[150].truth and got[150].gait == "D"
    assert src.duration_ns == 199 * 20_000_000 and src.position_ns == src.duration_ns


@pytest.mark.parametrize("speed", [0.5, 1.0, 4.0])
def test_frames_are_due_at_recording_time_over_speed(run_file: Path, speed: float) -> None:
    src = FakeTimeReplay(run_file, speed=speed)
    delivered = []
    with src:
        for sample in src:
            delivered.append((src.now - 100.0, sample.frame.t_ns / 1e9))
            if len(delivered) == 60:
                break
    for wall, t in delivered:
        assert wall == pytest.approx(t / speed, abs=1e-9)


def test_set_speed_changes_the_pace_from_the_next_frame(run_file: Path) -> None:
    src = FakeTimeReplay(run_file, speed=1.0)
    it = iter(src)
    for _ in range(11):
        next(it)
    t_switch = src.now
    src.set_speed(10.0)
    nxt = next(it)
    after = next(it)
    assert nxt.frame.t_ns == 11 * 20_000_000
    assert src.now - t_switch == pytest.approx(0.002, abs=1e-9)  # one frame at 10x
    assert after.frame.t_ns == 12 * 20_000_000


def test_pause_blocks_delivery_until_resume(run_file: Path) -> None:
    src = ReplaySource(run_file, speed=None)
    got: list[int] = []
    first = threading.Event()
    done = threading.Event()

    def consume() -> None:
        for s in src:
            got.append(s.frame.t_ns)
            first.set()
            if len(got) == 5:
                src.pause()
        done.set()

    with src:
        src.pause()
        worker = threading.Thread(target=consume, daemon=True)
        worker.start()
        assert not first.wait(0.3) and got == []  # paused before the first frame
        src.resume()
        assert first.wait(5)
        assert not done.wait(0.3)  # paused again after five frames
        assert len(got) == 5 and src.paused and src.info()["paused"]
        src.resume()
        assert done.wait(10)
    assert len(got) == 200


def test_seek_jumps_to_the_first_frame_at_or_after_the_time(run_file: Path) -> None:
    with ReplaySource(run_file, speed=None) as src:
        assert src.seek(1_000_000_000) == 50
        assert next(iter(src)).frame.t_ns == 1_000_000_000
        assert src.seek(1_010_000_000) == 51  # between frames: the next one
        assert src.position_ns == 1_020_000_000
        assert src.seek(0) == 0 and src.seek_count == 3
        assert next(iter(src)).frame.t_ns == 0


def test_seek_outside_the_recording_is_refused_with_the_accepted_range(run_file: Path) -> None:
    with ReplaySource(run_file, speed=None) as src:
        for bad in (src.duration_ns + 1, -1):
            with pytest.raises(ValueError, match=r"accepted 0\.\.3980000000 ns"):
                src.seek(bad)
        with pytest.raises(ValueError, match="integer ns"):
            src.seek(1.5)  # type: ignore[arg-type]


@pytest.mark.parametrize("bad", [0, -1, 0.05, 25, True])
def test_bad_speeds_name_the_accepted_range(run_file: Path, bad: float) -> None:
    with pytest.raises(ValueError, match=r"0\.1\.\.20"):
        ReplaySource(run_file, speed=bad)
    src = ReplaySource(run_file, speed=1.0)
    with pytest.raises(ValueError, match=r"0\.1\.\.20"):
        src.set_speed(bad)
    assert src.speed == 1.0


def test_loop_restarts_with_time_still_increasing(run_file: Path) -> None:
    with ReplaySource(run_file, speed=None, loop=True) as src:
        times = []
        for s in src:
            times.append(s.frame.t_ns)
            if len(times) == 450:
                break
    assert np.all(np.diff(times) > 0)
    assert times[200] == src.duration_ns + 20_000_000  # one frame after the first pass
    assert src.info()["loop_index"] == 2


def test_gait_commands_are_accepted_but_the_recorded_gait_is_reported(run_file: Path) -> None:
    with ReplaySource(run_file, speed=None) as src:
        src.command_gait(get_gait("C"))
        samples = list(src)
    assert src.commanded_gait == get_gait("C")
    assert {s.gait for s in samples} == {"A", "D"} and src.gait.name == "D"


def test_bad_files_give_clear_errors(tmp_path: Path) -> None:
    text = tmp_path / "x.mcap"
    text.write_text("nope nope nope")
    with pytest.raises(NotMcapError, match="not an MCAP file"):
        ReplaySource(text)
    full = tmp_path / "full.mcap"
    write_run(full, n=300)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(full.read_bytes()[:5000])
    with pytest.raises(UnfinishedRecordingError, match="gaitwise recover"):
        ReplaySource(cut)
    nosensors = tmp_path / "power.mcap"
    with Recorder(nosensors, metadata={}) as rec:
        rec.write("/power", PowerMsg(t_ns=0, battery_v=1, battery_a=1, power_w=1, energy_j=0,
                                     distance_m=0))
    with pytest.raises(MissingChannelError, match="/robot/sensors"):
        ReplaySource(nosensors)
    before = hashlib.sha256(full.read_bytes()).hexdigest()
    with ReplaySource(full, speed=None) as src:
        list(src)
    assert hashlib.sha256(full.read_bytes()).hexdigest() == before


@dataclass
class NoSnapshotEngine:
    """A stateful fake pipeline: its state depends on every frame seen, in order."""

    n: int = 0
    acc: float = 0.0
    auto: bool = True

    def step(self, frame: Any, gait: Any) -> list[Any]:
        self.n += 1
        self.acc = 0.9 * self.acc + float(frame.motor_current_a[0]) + get_gait(gait).fc_hz
        return [("tick", frame.t_ns)] if self.n % 50 == 0 else []

    def set_gait(self, name: str, *, source: str = "operator") -> None:
        pass

    def reset(self) -> None:
        self.n, self.acc = 0, 0.0


class CountingEngine(NoSnapshotEngine):
    """The same, rewindable: block steps, snapshots, the latest estimate and decision."""

    last_estimate = None
    last_decision = None

    def step_block(self, block: Any, gaits: Any) -> list[Any]:
        return [e for k in range(len(block)) for e in self.step(block.frame(k), gaits[k])]

    def snapshot(self) -> tuple[int, float]:
        return (self.n, self.acc)

    def restore(self, snap: tuple[int, float]) -> None:
        self.n, self.acc = snap


@pytest.mark.parametrize("engine_cls", [CountingEngine, NoSnapshotEngine])
def test_rewinder_state_equals_a_straight_run(run_file: Path, engine_cls: type) -> None:
    track = ReplaySource(run_file, speed=None).track
    truth_engine = engine_cls()
    PipelineRewinder(track, truth_engine).run(0, 200)  # forward pass (takes snapshots)
    rewinder = PipelineRewinder(track, engine_cls(), snapshot_every_s=0.5)
    rewinder.state_at(200)
    for target in (150, 37, 199, 0, 120, 120):
        rewinder.state_at(target)
        straight = engine_cls()
        PipelineRewinder(track, straight).run(0, target)
        assert (rewinder.engine.n, rewinder.engine.acc) == (straight.n, straight.acc)
    assert rewinder.can_snapshot == (engine_cls is CountingEngine)


def test_rewinder_refuses_an_engine_it_cannot_rewind(run_file: Path) -> None:
    class Bare:
        def step(self, frame: Any, gait: Any) -> list[Any]:
            return []

    track = ReplaySource(run_file, speed=None).track
    with pytest.raises(TypeError, match="reset"):
        PipelineRewinder(track, Bare()).state_at(10)


class _TruthBank:
    """Stand-in classifier bank: the terrain under each packet, every fifth one wrong."""

    terrains = ("concrete", "grass", "dry_sand", "wet_sand")

    def __init__(self, t_ns: np.ndarray, terrain: list[str]) -> None:
        self.t_ns, self.terrain = t_ns, terrain

    def classify(self, packet: Any) -> tuple[tuple[float, ...], dict[str, float], str]:
        i = min(int(np.searchsorted(self.t_ns, packet.t_end_ns)), len(self.terrain) - 1)
        true = self.terrain[i]
        label = (self.terrains[(self.terrains.index(true) + 1) % 4]
                 if packet.cycle_index % 5 == 4 else true)
        return (0.0,), {t: (0.7 if t == label else 0.1) for t in self.terrains}, label


@pytest.mark.slow
def test_rewinding_the_real_engine_gives_the_events_of_a_straight_run(tmp_path: Path) -> None:
    from backend.core.samples import Sample
    from backend.sim.simulate import simulate
    from pipeline.config import PipelineConfig
    from pipeline.engine import GaitAdaptation

    run = simulate("thesis-trials", "B", seed=0, duration_s=90)
    path = tmp_path / "sim.mcap"
    with Recorder(path, metadata={}) as rec:
        for i in range(len(run.frames)):
            rec.record_sample(Sample(run.frames.frame(i), run.truth.truth(i), "B"))
    track = ReplaySource(path, speed=None).track
    bank = _TruthBank(run.truth.t_ns, [str(x) for x in run.truth.terrain])

    def engine() -> GaitAdaptation:
        return GaitAdaptation(bank, PipelineConfig(), initial_gait="B")

    n, k = len(track), 2777
    straight = PipelineRewinder(track, engine())
    head = straight.run(0, k)
    tail = straight.run(k, n)
    assert head and tail
    # Fresh engine, no snapshots: re-run from the start.
    fresh = PipelineRewinder(track, engine())
    fresh.state_at(k)
    assert fresh.run(k, n) == tail
    # After a full pass snapshots exist; seek back and forth, then continue from k.
    snap = PipelineRewinder(track, engine(), snapshot_every_s=10.0)
    snap.run(0, n)
    snap.state_at(4000)
    snap.state_at(k)
    assert snap.run(k, n) == tail



def _sample_engine_factory() -> tuple[Any, Any]:
    """The committed sample run (A -> B -> C -> B -> C -> D -> swim) and a factory of real
    engines over it."""
    from backend.recording.reader import Recording
    from pipeline.config import PipelineConfig
    from pipeline.engine import GaitAdaptation

    track = ReplaySource(SAMPLE_RUN, speed=None).track
    bank = TruthBank(Recording.open(SAMPLE_RUN, topics=("/robot/truth",)).truth(),
                     gaits=SAMPLE_GAITS)

    def engine() -> GaitAdaptation:
        return GaitAdaptation(bank, PipelineConfig(), initial_gait="A")

    return track, engine


def _engine_state(engine: Any) -> tuple[Any, ...]:
    return (engine.current_gait, engine.last_estimate, engine.last_decision, engine.dropped)


def test_seek_rebuilds_the_real_engine_state_of_a_straight_run() -> None:
    """After a seek to frame k the engine is where a straight run to k left it.

    The bank refuses gaits it was not trained for, so gaits handed over as anything but the
    recorded gait names would turn every packet into a ``no_classifier`` warning.
    """
    track, engine = _sample_engine_factory()
    n = len(track)
    # After the B -> C switch on dry sand (frame 1029) and before C -> D (1748), then deep
    # into the swim (from 2187, in the surf and the water).
    for k in (1500, 4000):
        straight = PipelineRewinder(track, engine())
        head = straight.run(0, k)
        codes = {getattr(e, "code", None) for e in head} - {None}
        assert "no_classifier" not in codes, codes
        assert any(type(e).__name__ == "TerrainEstimate" for e in head)
        expected_state = _engine_state(straight.engine)
        assert expected_state[1] is not None and expected_state[2] is not None
        expected_next = straight.run(k, min(n, k + 600))
        assert expected_next

        # Fresh engine (no snapshots): re-run from the start.
        fresh = PipelineRewinder(track, engine())
        fresh.state_at(k)
        assert _engine_state(fresh.engine) == expected_state
        assert fresh.run(k, min(n, k + 600)) == expected_next

        # Snapshots from a full pass, a seek elsewhere first, then to k.
        snap = PipelineRewinder(track, engine(), snapshot_every_s=10.0)
        snap.run(0, n)
        snap.state_at(n - 10)
        snap.state_at(k)
        assert _engine_state(snap.engine) == expected_state
        assert snap.run(k, min(n, k + 600)) == expected_next
    assert straight.engine.current_gait == "swim"  # the recorded gaits were adopted


class SeekDuringWaitReplay(FakeTimeReplay):
    """A seek that takes the lock as the pacing wait times out: the wait reports a timeout
    (False), though the seek ran meanwhile (how a console step once landed on the frame the
    reader had read before the wait, 3.10 s, instead of its boundary)."""

    def __init__(self, *args: Any, seek_on_wait: int, to_ns: int, **kw: Any) -> None:
        super().__init__(*args, **kw)
        self.waits, self.seek_on_wait, self.to_ns = 0, seek_on_wait, to_ns

    def _wait(self, timeout_s: float) -> bool:
        self.waits += 1
        if self.waits == self.seek_on_wait:
            self.seek(self.to_ns)  # (the condition's lock is reentrant)
        return super()._wait(timeout_s)


def test_a_seek_as_the_pacing_wait_times_out_delivers_the_seeks_frame(run_file: Path) -> None:
    src = SeekDuringWaitReplay(run_file, speed=1.0, seek_on_wait=5, to_ns=150 * 20_000_000)
    it = iter(src)
    got = [next(it).frame.t_ns for _ in range(5)]
    assert got == [i * 20_000_000 for i in range(5)]
    after = next(it)  # frame 5's wait is the one the seek interrupts
    assert after.frame.t_ns == 150 * 20_000_000
    assert src.position_ns == 150 * 20_000_000
    assert src.delivered_seek_count == src.seek_count == 1
    assert next(it).frame.t_ns == 151 * 20_000_000
