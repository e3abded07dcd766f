"""GaitAdaptation: frames in, events out — the thesis's Algorithm 1 as one on-line object.

::

    frame ─▶ Packetizer ─▶ packet ─▶ ClassifierBank[packet.gait] ─▶ posteriors
                                                                      │
             GaitDecision ◀── GaitSwitcher ◀── TerrainEstimate ◀── identifier
                                (map, value of switch, dwell)       (window rule or Bayes)

``step(frame, gait)`` is the live path (one frame at a time); ``step_block(block, gaits)``
is the batch path for replays and experiments and gives the same events. Bad input never
raises out of either: an unusable cycle becomes a ``PacketClassified(usable=False)`` with its
reason, plus a ``PipelineWarning`` with the cumulative count of that reason (a cycle lost to
a gait change is expected and gets no warning).

The gait the robot walks is tracked, not assumed: when the source reports a different gait
(an operator command, or a replayed recording), the engine adopts it. With ``auto`` off (the
operator holds the gait) the rule is still evaluated and explained, but never switches.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any, Protocol

import numpy as np

from pipeline.adapt import (
    FORCED_VALUE,
    UNKNOWN_TERRAIN,
    GaitSwitcher,
    MeasuredUtility,
    UtilityTable,
    measured_gait_map,
)
from pipeline.config import PipelineConfig
from pipeline.drops import DropLog
from pipeline.events import (
    GaitDecision,
    PacketClassified,
    PipelineEvent,
    PipelineWarning,
    TerrainEstimate,
)
from pipeline.frames import FrameBlock, SensorFrame
from pipeline.gaits import CATALOGUE
from pipeline.identify.trust import GaitTrust
from pipeline.identify.unknown import ShiftStretch, StretchVerdict, UnknownStretch
from pipeline.identify.window import TrustedIdentifier
from pipeline.learning import (
    Run,
    bank_gaits,
    bank_terrains,
    fit_bank,
)
from pipeline.packets import Packet, Packetizer
from pipeline.windows import GRID_RATE_HZ, WindowPacketizer, make_packetizer

_isfinite = math.isfinite  # one lookup per call on the per-packet path
_INF = math.inf


class Bank(Protocol):
    """What the engine needs from a classifier bank (pipeline/bank.py ``ClassifierBank``).

    Optional, looked up by name: ``novelty``, ``unknown_test`` (the unknown-terrain test),
    and ``live_test`` with ``classify_features``: a bank with both gets the classifier's
    features from the stretch's product, and its ``classify`` is then not called for a
    gait that has a stretch test.
    """

    def classify(self, packet: Packet) -> tuple[Any, Mapping[str, float], str]: ...


@dataclass(frozen=True)
class EngineSnapshot:
    """Opaque full state of a ``GaitAdaptation`` (for replay seek); restore any number of times."""

    state: dict[str, Any]


# Set at construction and never changed by stepping: not part of a snapshot. (The identifier
# is, through its own get_state / set_state.)
_FIXED_ATTRS = frozenset({
    "bank", "config", "_switcher", "_packetizer_template", "trust", "terrains",
    "_bank_gaits", "initial_gait", "_ident", "_novelty", "_tests", "_live",
    "_classify_features", "_slow_below",
})


class GaitAdaptation:
    """On-line terrain identification and gait switching.

    Parameters
    ----------
    bank : ClassifierBank
        One trained classifier per gait; ``classify(packet) -> (features, posteriors, label)``
        and ``terrains``.
    config : PipelineConfig
    initial_gait : str
        Catalogue gait the robot starts in (the thesis starts at random; we start where the
        runtime says).
    utility_table : UtilityTable, optional
        Speed and energy per metre per terrain x fc; default the facts.json calibration.
    trust : mapping gait -> GaitTrust, optional
        Per-gait likelihood trust for the Bayes filter (``train`` measures it);
        default ``bank.trust`` if the bank carries one (``backend.models.training.load_bank``
        attaches the trust saved with the model), else none (posteriors as they are).
    packetizer : Packetizer or WindowPacketizer, optional
        A configured packetizer; default the one ``config.packets`` names
        (``Packetizer()``: reference leg 0, 30 samples; or ``WindowPacketizer(window_s=
        config.window_s, rate_hz=config.window_rate_hz)``).
    measured : MeasuredUtility, optional
        Speeds and energies per metre measured on the robot's logs, used when
        ``config.utility_source == "measured"``; default ``bank.measured`` if the bank
        carries them (``backend.models.store.load_bank`` attaches them).
    """

    def __init__(
        self,
        bank: Bank,
        config: PipelineConfig | None = None,
        *,
        initial_gait: str = "A",
        utility_table: UtilityTable | None = None,
        trust: Mapping[str, GaitTrust] | None = None,
        packetizer: Packetizer | WindowPacketizer | None = None,
        measured: MeasuredUtility | None = None,
    ) -> None:
        if initial_gait not in CATALOGUE:
            raise ValueError(
                f"initial_gait must be one of {sorted(CATALOGUE)}, got {initial_gait!r}"
            )
        self.bank = bank
        self.config = config if config is not None else PipelineConfig()
        self.terrains = bank_terrains(bank)
        self._bank_gaits = bank_gaits(bank)
        self.initial_gait = initial_gait
        if trust is None:
            trust = getattr(bank, "trust", None)
        self.trust: dict[str, GaitTrust] = dict(trust or {})
        c = self.config
        table: UtilityTable | MeasuredUtility | None = utility_table
        gait_map = c.gait_map
        if c.utility_source == "measured":
            if measured is None:
                measured = getattr(bank, "measured", None)
            if not isinstance(measured, MeasuredUtility) or not measured.terrains:
                raise ValueError(
                    "PipelineConfig.utility_source='measured' needs terrain properties "
                    "measured on the robot's logs (a model trained with `gaitwise train "
                    "--recordings` on runs with a speed source); this model has none")
            table = measured
            gait_map = measured_gait_map(measured, kind=c.utility, weight=c.tradeoff_weight,
                                         base=c.gait_map)
        self._switcher = GaitSwitcher(
            gait_map,
            utility=c.utility,
            tradeoff_weight=c.tradeoff_weight,
            switch_threshold=c.switch_threshold,
            min_dwell_cycles=c.min_dwell_cycles,
            table=table,
            allowed=self._bank_gaits,
            rule=c.decision,
        )
        self._packetizer = (packetizer if packetizer is not None
                            else make_packetizer(c.packets, c.window_s, c.window_rate_hz))
        self._packetizer_template = copy.deepcopy(self._packetizer)
        # A window grid faster than the default was picked from logs at least that fast
        # (``grid_rate_for``): a log giving under 3/4 of its points per window reads
        # smoother than the model learnt, said once (None: nothing to say).
        pk = self._packetizer
        self._slow_below: float | None = (
            0.75 * pk.n_grid if isinstance(pk, WindowPacketizer)
            and pk.rate_hz > GRID_RATE_HZ else None)
        # Each packet weighed by the trust of the classifier (gait) that made it.
        self._ident = TrustedIdentifier(self.terrains, c, self.trust)
        # The unknown-terrain test: the bank's ``novelty(packet)`` (None for a gait whose
        # model has none, e.g. an old model file), and the stretch rule over its flags.
        novelty = getattr(bank, "novelty", None) if c.unknown_test else None
        self._novelty = novelty if callable(novelty) else None
        self._stretch = UnknownStretch(c.unknown_window, c.unknown_min_flagged)
        # The stretch test of the "shift" rule: the gait's fitted test (None for a bank
        # without ``unknown_test`` or a model fitted before the stretch calibration, which
        # then count per-packet flags).
        tests = getattr(bank, "unknown_test", None) if c.unknown_rule == "shift" else None
        self._tests = tests if callable(tests) else None
        self._shift = ShiftStretch(c.unknown_spread_factor)
        # A bank whose classifiers take features computed elsewhere (``classify_features``)
        # and that gives each gait's test with its classifier's projection (``live_test``):
        # the stretch's product computes the features too.
        by_features = getattr(bank, "classify_features", None)
        live = getattr(bank, "live_test", None)
        fused = self._tests is not None and callable(by_features) and callable(live)
        self._classify_features: Any = by_features if fused else None
        self._live: Any = live if fused else None
        self.reset()

    # ------------------------------------------------------------------ state

    def reset(self) -> None:
        """Back to the state after construction (packetizer, identifier, gait, counts)."""
        self._packetizer = copy.deepcopy(self._packetizer_template)
        self._ident.reset()
        self._gait = self.initial_gait
        self._auto = True
        self._walked: str | None = None
        # Large, so the first decision is not held back by the dwell.
        self._since_switch = 1 << 30
        self._drops = DropLog()
        self._stalled_seen = 0
        self._n_packets = 0
        self._last_estimate: TerrainEstimate | None = None
        self._last_decision: GaitDecision | None = None
        self._stretch.reset()
        self._shift.reset()
        self._shift_unknown = False
        self._shift_active = False
        self._verdict: StretchVerdict | None = None
        self._unknown_verdict: StretchVerdict | None = None
        self._last_novelty: tuple[float, float] | None = None
        self._no_test_warned: set[str] = set()
        self._slow_warned = False

    @property
    def current_gait(self) -> str:
        """The gait the robot walks (as decided, commanded or reported by the source)."""
        return self._gait

    @property
    def auto(self) -> bool:
        """Whether the engine decides the gait (False while the operator holds it)."""
        return self._auto

    @auto.setter
    def auto(self, value: bool) -> None:
        self._auto = bool(value)

    @property
    def dropped(self) -> dict[str, int]:
        """Cumulative count of unusable cycles by reason."""
        return dict(self._drops.counts)

    def model_hash(self) -> str | None:
        """The bank's model hash (recorded in MCAP metadata), if the bank has one."""
        fn = getattr(self.bank, "model_hash", None)
        return str(fn()) if callable(fn) else None

    @property
    def last_estimate(self) -> TerrainEstimate | None:
        return self._last_estimate

    @property
    def last_decision(self) -> GaitDecision | None:
        return self._last_decision

    def set_gait(self, name: str, *, source: str = "operator") -> None:
        """The gait was changed from outside.

        ``source="operator"``: the operator overrides, so ``auto`` turns off until set back.
        ``source="command"``: the runtime applied a gait (e.g. an auto decision); tracking only.
        """
        if name not in CATALOGUE:
            raise ValueError(f"gait must be one of {sorted(CATALOGUE)}, got {name!r}")
        if source not in ("operator", "command"):
            raise ValueError(f"source must be 'operator' or 'command', got {source!r}")
        if name != self._gait:
            self._gait = name
            self._since_switch = 0
        if source == "operator":
            self._auto = False

    def snapshot(self) -> EngineSnapshot:
        """The full state, for ``restore`` (replay seek)."""
        state = {k: v for k, v in self.__dict__.items() if k not in _FIXED_ATTRS}
        return EngineSnapshot(state=copy.deepcopy({**state, "_ident": self._ident.get_state()}))

    def restore(self, snap: EngineSnapshot) -> None:
        """Return to a snapshot's state exactly (the snapshot stays valid)."""
        state = copy.deepcopy(snap.state)
        self._ident.set_state(state.pop("_ident"))
        self.__dict__.update(state)

    # ------------------------------------------------------------------ stepping

    def step(self, frame: SensorFrame, gait: str | None = None) -> list[PipelineEvent]:
        """Feed one frame; return the events it caused (usually none).

        Parameters
        ----------
        frame : SensorFrame
        gait : str, optional
            The gait this frame was walked with, if the source knows it; else the engine's
            current gait.
        """
        try:
            walked = self._track(gait)
            packets = self._packetizer.push(frame, walked)
        except Exception as exc:  # §7: never an exception out of step
            detail = f"{type(exc).__name__}: {exc}"
            return [self._drops.warn(_frame_time(frame), "internal_error", detail)]
        events: list[PipelineEvent] = []
        if self._packetizer.dropped.get("stalled", 0) != self._stalled_seen:
            events.extend(self._stall_warning(_frame_time(frame)))
        for packet in packets:
            self._on_packet(packet, events)
        return events

    def step_block(
        self, block: FrameBlock, gaits: Sequence[str] | str | None = None
    ) -> list[PipelineEvent]:
        """Feed many frames at once (replays, experiments); same events as ``step`` per frame.

        Parameters
        ----------
        block : FrameBlock, n frames
        gaits : str or sequence of str (n,), optional
            Gait of each frame (or one for all); default the current gait for all. Decisions
            made inside the block do not change the gaits given here (a replay).
        """
        n = len(block)
        if gaits is None:
            gait_list: list[str] = [self._gait] * n
        elif isinstance(gaits, str):
            gait_list = [gaits] * n
        else:
            gait_list = [str(g) for g in gaits]
            if len(gait_list) != n:
                raise ValueError(f"gaits has {len(gait_list)} entries for {n} frames")
        events: list[PipelineEvent] = []
        start = 0
        while start < n:
            # One segment per run of equal gaits, so gait tracking happens at the same
            # frame as in step().
            g = gait_list[start]
            stop = start + 1
            while stop < n and gait_list[stop] == g:
                stop += 1
            try:
                walked = self._track(g)
                packets = self._packetizer.push_block(block.slice(start, stop), walked)
            except Exception:
                # Fall back to the frame path, which turns any failure into a warning.
                for i in range(start, stop):
                    events.extend(self.step(block.frame(i), g))
                start = stop
                continue
            for packet in packets:
                self._on_packet(packet, events)
            if self._packetizer.dropped.get("stalled", 0) != self._stalled_seen:
                events.extend(self._stall_warning(int(block.t_ns[stop - 1])))
            start = stop
        return events

    # ------------------------------------------------------------------ internals

    def _track(self, gait: str | None) -> str:
        """The gait this frame was walked with; adopt a change the source reports."""
        if gait is None:
            return self._gait
        if gait != self._walked:
            self._walked = gait
            # Only catalogue gaits become the current gait ("halt" and the like do not).
            if gait in CATALOGUE and gait != self._gait:
                self._gait = gait
                self._since_switch = 0
        return gait

    def _stall_warning(self, t_ns: int) -> list[PipelineEvent]:
        total = self._packetizer.dropped.get("stalled", 0)
        new = total - self._stalled_seen
        self._stalled_seen = total
        new = max(new, 0)
        self._since_switch += new
        if self._walked is not None and self._walked not in CATALOGUE:
            # The source says the legs are stopped on purpose (e.g. "halt"): no warning.
            self._drops.count("halted", new)
            return []
        return [self._drops.warn(t_ns, "stalled") for _ in range(new)]

    def _drop(
        self, packet: Packet, reason: str, events: list[PipelineEvent], detail: str = ""
    ) -> None:
        self._ident.skip()
        events.append(
            PacketClassified(
                t_ns=packet.t_end_ns,
                cycle_index=packet.cycle_index,
                gait=packet.gait,
                t_start_ns=packet.t_start_ns,
                features=(),
                posteriors={},
                label=None,
                usable=False,
                reason=reason,
            )
        )
        warning = self._drops.drop(packet.t_end_ns, reason, detail)
        if warning is not None:
            events.append(warning)

    def _on_packet(self, packet: Packet, events: list[PipelineEvent]) -> None:
        self._n_packets += 1
        self._since_switch += 1
        if not packet.usable:
            self._drop(packet, packet.reason or "unusable", events)
            return
        if self._bank_gaits is not None and packet.gait not in self._bank_gaits:
            self._drop(packet, "no_classifier", events, f"gait {packet.gait!r}")
            return
        if self._slow_below is not None and packet.n_frames < self._slow_below:
            self._warn_slow_log(packet, events)
        # The unknown-terrain test (issue 10 §5: its cost per packet is budgeted): one branch
        # for an engine without it, plain locals for one with it.
        test = fused = projection = None
        tested = self._novelty is not None
        if tested and self._tests is not None:
            if self._live is not None:
                live = self._live(packet.gait)
                if live is not None:
                    test, projection = live
            else:
                test = self._tests(packet.gait)
            if test is not None and not test.stretch_window:
                test = None  # a model fitted before the stretch calibration: the count rule
        failed: Exception | None = None
        if test is not None:
            # The packet into the stretch first: the same product gives the classifier's
            # features (the packet read once for both). A failure is said once the classifier
            # has kept the packet (one of the wrong size it drops, naming the size).
            try:
                fused = self._shift.project(packet.gait, packet.data.reshape(-1), test,
                                            projection)
            except Exception as exc:  # a broken test must not stop the classification
                self._shift.discard()
                failed, test, tested = exc, None, False
        try:
            if fused is not None:
                f, values = fused
                features, posteriors, label = self._classify_features(packet.gait, f, values)
            else:
                features, posteriors, label = self.bank.classify(packet)
            post = np.array([float(posteriors.get(t, 0.0)) for t in self.terrains])
            if not np.all(np.isfinite(post)):
                raise ValueError("non-finite posteriors")
        except Exception as exc:
            if test is not None:
                self._shift.discard()  # never judged: the stretch goes on without it
            self._drop(packet, "classifier_error", events, f"{type(exc).__name__}: {exc}")
            return
        if failed is not None:
            self._test_failed(packet, events, failed)
        t = packet.t_end_ns
        novelty: tuple[float, float] | None = None
        if test is not None:
            # The stretch's judgement. The packet's own score is judged against the ground
            # walked: threshold x its level as last known (read before this packet's verdict
            # may change it).
            shift = self._shift
            level = shift.known_level
            try:
                score, self._verdict = shift.judge(label)
            except Exception as exc:
                self._verdict = None
                self._test_failed(packet, events, exc)
                score = math.nan
            threshold = test.threshold * level
            if score < _INF and threshold < _INF:  # finite: neither is NaN, inf or -inf
                # (a score is >= 0 or NaN; a test's threshold is finite, level >= 1)
                novelty = (score, threshold)
        elif tested:
            novelty = self._check_unknown(packet, events)
        novel = False
        if novelty is None:
            test = None
            shown: tuple[float | None, float | None] = (None, None)
        else:
            shown = novelty
            novel = novelty[0] > novelty[1]
        events.append(
            PacketClassified(
                t_ns=t,
                cycle_index=packet.cycle_index,
                gait=packet.gait,
                t_start_ns=packet.t_start_ns,
                features=tuple(float(x) for x in np.ravel(features)),
                posteriors={k: float(v) for k, v in posteriors.items()},
                label=label,
                novelty=shown[0],
                novelty_threshold=shown[1],
                novel=novel,
            )
        )
        s = self._stretch
        self._shift_active = test is not None  # (test is None also when it gave no score)
        if self._shift_active:
            was_unknown = self._shift_unknown
            # While a new gait's stretch fills (W - 1 packets after a switch) or the stretch
            # spans a change of the classifiers' names (not tested), unknown ground
            # stays unknown as long as its packets are flagged one by one: a switch on
            # unknown ground (the safe gait, walk or swim) does not make it known, and known
            # ground after it (wet sand after the surf) is known at its first fitting packet.
            unknown = (was_unknown and novel if self._verdict is None
                       else self._verdict.unknown)
            self._shift_unknown = unknown
            if self._verdict is not None and self._verdict.unknown:
                self._unknown_verdict = self._verdict
        else:
            self._verdict = None
            self._shift_unknown = False
            was_unknown = novelty is not None and s.seen > 0 and s.flagged >= s.min_flagged
            unknown = novelty is not None and s.update(novel)
        if was_unknown and not unknown:
            # Known ground again: what the filter gathered on the unknown stretch was the
            # classifiers' names for ground they do not know, no evidence of a trained
            # terrain, so it starts afresh (else it would switch on that name on exit).
            self._ident.reset()
        ident = self._ident.update(post, label=label, gait=packet.gait)
        if novelty is not None:
            self._last_novelty = novelty
        if ident is None:
            return
        why = self._unknown_why() if unknown else None
        estimate = TerrainEstimate(
            t_ns=t,
            terrain=UNKNOWN_TERRAIN if unknown else ident.terrain,
            confidence=ident.confidence,
            strategy=ident.strategy,
            packets_used=ident.packets_used,
            posteriors=ident.posteriors,
            unknown=unknown,
            nearest=ident.terrain,
            unknown_reason=why,
        )
        self._last_estimate = estimate
        events.append(estimate)
        if why is not None:
            dec = self._switcher.decide_unknown(
                why,
                nearest=ident.terrain,
                confidence=ident.confidence,
                strategy=ident.strategy,
                packets_used=ident.packets_used,
                current_gait=self._gait,
                cycles_since_switch=self._since_switch,
                auto=self._auto,
                safe_gait=self.config.unknown_gait,
                posteriors=ident.posteriors,
            )
        else:
            dec = self._switcher.decide(
                ident.terrain,
                ident.confidence,
                strategy=ident.strategy,
                packets_used=ident.packets_used,
                current_gait=self._gait,
                cycles_since_switch=self._since_switch,
                auto=self._auto,
                posteriors=ident.posteriors,
            )
            # A forced switch (the gait walked cannot move where the classifiers say the
            # robot is: walking into the surf, swimming ashore) is made on a flagged packet
            # too, as on an unknown stretch (``decide_unknown``): holding would stall.
            if novel and dec.switched and dec.explanation.value != FORCED_VALUE:
                dec = self._hold_on_flagged(dec, novelty)
        decision = GaitDecision(
            t_ns=t,
            current_gait=dec.current_gait,
            chosen_gait=dec.chosen_gait,
            switched=dec.switched,
            explanation=dec.explanation,
        )
        if dec.switched:
            self._gait = dec.chosen_gait
            self._since_switch = 0
        self._last_decision = decision
        events.append(decision)

    def _check_unknown(self, packet: Packet, events: list[PipelineEvent]
                       ) -> tuple[float, float] | None:
        """(score, threshold) of the bank's per-packet unknown-terrain test (the count rule),
        or None without one (said once per gait as a warning, so an old model's missing reject
        option is not silent). The stretch rule's path is in ``_on_packet``."""
        if self._novelty is None:
            return None
        self._verdict = None
        try:
            out = self._novelty(packet)
        except Exception as exc:  # a broken test must not stop the classification
            self._test_failed(packet, events, exc)
            return None
        if out is None:
            self._no_test(packet, events, (
                "the model has no unknown-terrain test for this gait (an older model file): "
                "unfamiliar ground is named as a trained terrain; retrain to get the reject "
                "option"))
            return None
        score, threshold = float(out[0]), float(out[1])
        if not (_isfinite(score) and _isfinite(threshold)):
            return None
        return score, threshold

    def _warn_slow_log(self, packet: Packet, events: list[PipelineEvent]) -> None:
        """Said once: the log is slower than the grid the model's windows were cut on."""
        if self._slow_warned:
            return
        self._slow_warned = True
        pk = self._packetizer
        assert isinstance(pk, WindowPacketizer)
        events.append(PipelineWarning(
            t_ns=packet.t_end_ns, code="log_slower_than_grid",
            message=f"a {pk.window_s:g} s window holds {packet.n_frames} frames, fewer than "
                    f"the model's {pk.rate_hz:g} Hz grid has points ({pk.n_grid}; a grid "
                    "picked from logs at least that fast, or set by --window-rate): this "
                    "log's windows read smoother than logs at the grid's rate, so terrains "
                    "may be named wrongly; train a model on logs at this rate"))

    def _test_failed(self, packet: Packet, events: list[PipelineEvent], exc: Exception
                     ) -> None:
        self._no_test(packet, events, "the unknown-terrain test failed "
                      f"({type(exc).__name__}: {exc})")

    def _no_test(self, packet: Packet, events: list[PipelineEvent], detail: str) -> None:
        """No score for this packet: warned once per gait (the warning is all it costs)."""
        if packet.gait not in self._no_test_warned:
            self._no_test_warned.add(packet.gait)
            events.append(PipelineWarning(
                t_ns=packet.t_end_ns, code="no_unknown_test",
                message=f"gait {packet.gait}: {detail}"))

    def _hold_on_flagged(self, dec: Any, novelty: tuple[float, float] | None) -> Any:
        """No switch on a packet that fits no trained terrain, before the stretch is called
        unknown: it is a boundary straddle (a known packet follows, and the switch with it)
        or the start of unknown ground (then the gait is held anyway); either way the name
        the classifiers give it is not to be acted on."""
        score, threshold = novelty if novelty is not None else (float("nan"),) * 2
        s = self._stretch
        v = self._verdict
        if self._shift_active:
            state = ("" if v is None else
                     f"; the last {v.window} packets: shift {v.ratio:.2f} of its threshold, "
                     f"level {v.level:.2f} of {v.spread_factor:g}")
            reason = (f"kept {dec.current_gait}: would switch to {dec.chosen_gait} "
                      f"({dec.explanation.reason}), but the latest packet fits no trained "
                      f"terrain (score {score:.2f} > threshold {threshold:.2f} at the "
                      f"ground's level{state})")
        else:
            reason = (f"kept {dec.current_gait}: would switch to {dec.chosen_gait} "
                      f"({dec.explanation.reason}), but the latest packet fits no trained "
                      f"terrain (score {score:.2f} > threshold {threshold:.2f}; {s.flagged} "
                      f"of the last {s.seen} flagged, {s.min_flagged} of {s.window} make it "
                      "unknown)")
        return replace(dec, chosen_gait=dec.current_gait, switched=False,
                       explanation=replace(dec.explanation, reason=reason))

    def _unknown_why(self) -> str:
        v = self._verdict
        if self._shift_active and (v is None or not v.unknown) and self._unknown_verdict:
            u = self._unknown_verdict
            return (f"the ground was unknown before the switch (the last {u.window} packets "
                    f"then: shift {u.ratio:.2f} of its threshold, level {u.level:.1f} of "
                    f"{u.spread_factor:g}); this gait's stretch test needs {u.window} packets")
        if v is not None and v.unknown:
            if v.ratio > 1.0:
                return (f"the mean of the last {v.window} packets lies off every trained "
                        f"terrain by {v.ratio:.2f} times what their spread explains "
                        f"(threshold 1)")
            return (f"the last {v.window} packets stray {v.level:.1f} times as far from every "
                    f"trained terrain as training packets did (limit {v.spread_factor:g})")
        s = self._stretch
        score, threshold = self._last_novelty if self._last_novelty else (float("nan"),) * 2
        return (f"{s.flagged} of the last {s.seen} packets fit no trained terrain "
                f"(latest score {score:.2f}, threshold {threshold:.2f})")

    # ------------------------------------------------------------------ training

    @classmethod
    def train(
        cls,
        runs: Sequence[Run],
        *,
        config: PipelineConfig | None = None,
        initial_gait: str = "A",
        utility_table: UtilityTable | None = None,
        random_state: int = 0,
        bank_factory: Any = None,
        progress: Any = None,
        **fit_options: Any,
    ) -> GaitAdaptation:
        """Train a bank (one classifier per gait) from labelled runs and wrap it in an engine.

        ``runs``, ``random_state``, ``bank_factory``, ``progress`` and ``fit_options`` are
        those of ``pipeline.learning.fit_bank``; ``config.classifier`` picks "linear" or
        "knn", and the bank's trust (measured on the training packets) goes into the
        engine.
        """
        cfg = config if config is not None else PipelineConfig()
        bank, trust = fit_bank(
            runs,
            classifier=cfg.classifier,
            floor=cfg.likelihood_floor,
            random_state=random_state,
            bank_factory=bank_factory,
            progress=progress,
            packets=cfg.packets,
            window_s=cfg.window_s,
            rate_hz=cfg.window_rate_hz,
            **fit_options,
        )
        return cls(
            bank,
            cfg,
            initial_gait=initial_gait,
            utility_table=utility_table,
            trust=trust,
        )


def _frame_time(frame: object) -> int:
    try:
        t = int(frame.t_ns)  # type: ignore[attr-defined]
        return t if -(1 << 63) <= t < (1 << 63) else 0
    except Exception:
        return 0
