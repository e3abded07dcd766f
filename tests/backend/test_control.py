"""Control: token, lease (force, expiry), override expiry, surf switches, halt, audit; heave."""

from __future__ import annotations

import math
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from backend.core.errors import Refused
from backend.core.schemas import OperatorCommandMsg
from backend.live.control import CommandRefused, Control
from pipeline.gaits import CATALOGUE, Gait
from pipeline.heave import HeaveTracker


class FakeClock:
    def __init__(self) -> None:
        self.t_ns = 1_000_000_000

    def __call__(self) -> int:
        return self.t_ns

    def advance(self, s: float) -> None:
        self.t_ns += int(s * 1e9)


class FakePlant:
    def __init__(self) -> None:
        self.gait = "A"
        self.terrain: str | None = "concrete"
        self.auto: str | None = "A"
        self.applied: list[str] = []
        self.halts = 0
        self.resumes = 0
        self.audits: list[OperatorCommandMsg] = []
        self.refused: list[OperatorCommandMsg] = []
        self.events: list[tuple[str, str]] = []

    def now_ns(self) -> int:
        return 42

    def current_gait(self) -> str:
        return self.gait

    def terrain_estimate(self) -> str | None:
        return self.terrain

    def auto_gait(self) -> str | None:
        return self.auto

    def apply_gait(self, gait: Gait) -> None:
        self.gait = gait.name
        self.applied.append(gait.name)

    def apply_halt(self) -> None:
        self.halts += 1

    def apply_resume(self) -> None:
        self.resumes += 1

    def audit(self, msg: OperatorCommandMsg) -> None:
        self.audits.append(msg)

    def audit_refused(self, msg: OperatorCommandMsg) -> None:
        self.refused.append(msg)

    def notify(self, kind: str, severity: str, message: str, details: dict[str, Any]) -> None:
        self.events.append((kind, message))


@pytest.fixture
def setup() -> tuple[Control, FakePlant, FakeClock]:
    plant, clock = FakePlant(), FakeClock()
    return Control(plant, token="secret", lease_timeout_s=10.0, clock=clock), plant, clock


def lease(control: Control, who: str = "alice", **kw: Any) -> str:
    _, result = control.execute(
        "lease", lambda: control.take_lease(who, lease_id=kw.get("lease_id"),
                                            force=kw.get("force", False),
                                            reason=kw.get("reason", "")),
        token="secret", lease_id=kw.get("lease_id"), operator=who, needs_lease=False)
    return result.lease_id


def cmd(control: Control, name: str, action: Any, lease_id: str | None,
        token: str | None = "secret", **kw: Any) -> OperatorCommandMsg:
    msg, _ = control.execute(name, action, token=token, lease_id=lease_id, **kw)
    return msg


def test_missing_or_wrong_token_is_401_audited_apart_and_changes_nothing(setup: Any) -> None:
    control, plant, _ = setup
    lid = lease(control)
    for token in (None, "wrong"):
        with pytest.raises(CommandRefused) as exc:
            cmd(control, "override", lambda: control.modes.override("B", expires_s=None,
                                                                   confirm=False), lid,
                token=token, operator="mallory")
        assert exc.value.status == 401 and exc.value.code == "unauthenticated"
        assert exc.value.audit.accepted is False and exc.value.audit.http_status == 401
    assert plant.gait == "A" and control.control == "auto"
    # The operator's log keeps only the real command; the refusals are recorded apart and
    # named as unauthenticated, not by the name they sent.
    assert [a.accepted for a in plant.audits] == [True]
    assert [(a.operator, a.code) for a in plant.refused] == [("unauthenticated",
                                                              "unauthenticated")] * 2
    assert control.refusals.total == 2


def test_a_flood_of_unauthenticated_commands_is_rate_limited_and_counted(setup: Any) -> None:
    control, plant, clock = setup
    for _ in range(100):
        with pytest.raises(CommandRefused):
            cmd(control, "halt", control.modes.halt, None, token="guess", needs_lease=False)
    assert control.refusals.total == 100 and len(plant.refused) == 20  # the burst
    assert plant.halts == 0 and plant.audits == []
    clock.advance(1.0)  # two more may be written a second later; the first says how many
    with pytest.raises(CommandRefused):
        cmd(control, "halt", control.modes.halt, None, token="guess", needs_lease=False)
    assert len(plant.refused) == 21 and plant.refused[-1].args["suppressed_before"] == 80


def test_text_a_client_sent_is_made_safe_before_it_is_audited(setup: Any) -> None:
    control, plant, _ = setup
    lid = lease(control)
    with pytest.raises(CommandRefused):
        cmd(control, "override", lambda: control.modes.override("\ud800", expires_s=None,
                                                               confirm=False), lid,
            args={"gait": "\ud800", "\udfff": ["x\x00"]}, reason="r\ud800")
    refused = plant.audits[-1]
    refused.model_dump_json()  # encodes: a lone surrogate would raise here
    assert refused.args == {"gait": "\ufffd", "\ufffd": ["x\ufffd"]}
    assert refused.reason == "r\ufffd" and refused.code == "invalid"


def test_command_without_lease_is_409_naming_the_holder(setup: Any) -> None:
    control, plant, _ = setup
    with pytest.raises(CommandRefused) as exc:
        cmd(control, "auto", control.modes.to_auto, None)
    assert exc.value.status == 409 and "take it first" in exc.value.message
    lease(control, "alice")
    with pytest.raises(CommandRefused) as exc:
        cmd(control, "override", lambda: control.modes.override("B", expires_s=None, confirm=False),
            "not-the-lease")
    assert exc.value.status == 409
    assert exc.value.extra["holder"] == "alice" and "alice" in exc.value.message
    assert plant.gait == "A"
    assert plant.audits[-1].refusal and "alice" in plant.audits[-1].refusal


def test_taking_the_lease_needs_force_and_a_reason(setup: Any) -> None:
    control, plant, _ = setup
    first = lease(control, "alice")
    with pytest.raises(CommandRefused) as exc:
        lease(control, "bob")
    assert exc.value.status == 409 and exc.value.extra["holder"] == "alice"
    with pytest.raises(CommandRefused) as exc:
        lease(control, "bob", force=True)
    assert exc.value.status == 422
    second = lease(control, "bob", force=True, reason="alice left her laptop")
    held = control.leases.lease
    assert second != first and held is not None and held.holder == "bob"
    assert plant.events[-1][0] == "lease_taken"
    # The old lease id no longer works.
    with pytest.raises(CommandRefused):
        cmd(control, "auto", control.modes.to_auto, first)


def test_lease_expires_when_its_holder_goes_silent_and_commands_renew_it(setup: Any) -> None:
    control, plant, clock = setup
    lid = lease(control, "alice")
    clock.advance(8)
    cmd(control, "auto", control.modes.to_auto, lid)  # renews
    clock.advance(8)
    control.tick()
    assert control.leases.lease is not None
    clock.advance(2.5)
    control.tick()
    assert control.leases.lease is None
    assert plant.events[-1][0] == "lease_expired"
    with pytest.raises(CommandRefused) as exc:
        cmd(control, "auto", control.modes.to_auto, lid)
    assert exc.value.status == 409
    # Once expired anyone may take it without force.
    assert lease(control, "bob")


def test_override_expires_back_to_auto_with_an_audit_record(setup: Any) -> None:
    control, plant, clock = setup
    lid = lease(control)
    plant.auto = "C"
    cmd(control, "override", lambda: control.modes.override("B", expires_s=5.0, confirm=False), lid)
    assert plant.gait == "B" and control.control == "override"
    assert control.override_remaining_s() == pytest.approx(5.0)
    clock.advance(3)
    control.tick()
    assert control.override_remaining_s() == pytest.approx(2.0)
    clock.advance(2.5)
    control.tick()
    assert control.control == "auto" and plant.gait == "C"
    last = plant.audits[-1]
    assert last.command == "auto" and last.operator == "system"
    assert last.from_state == "override:B" and last.to_state == "auto:C"


def test_unknown_gait_and_mode_are_422_listing_the_valid_ones(setup: Any) -> None:
    control, plant, _ = setup
    lid = lease(control)
    with pytest.raises(CommandRefused) as exc:
        cmd(control, "override", lambda: control.modes.override("fly", expires_s=None,
                                                               confirm=False),
            lid)
    assert exc.value.status == 422 and "A" in exc.value.extra["valid"]
    with pytest.raises(CommandRefused) as exc:
        cmd(control, "mode", lambda: control.modes.switch_mode("fly", confirm=False), lid)
    assert exc.value.status == 422 and exc.value.extra["valid"] == ["walk", "swim"]
    assert plant.applied == [] and control.control == "auto"
    assert [a.accepted for a in plant.audits[1:]] == [False, False]


def test_swim_on_land_needs_confirmation_in_surf_it_does_not(setup: Any) -> None:
    control, plant, _ = setup
    lid = lease(control)
    with pytest.raises(CommandRefused) as exc:
        cmd(control, "mode", lambda: control.modes.switch_mode("swim", confirm=False), lid)
    assert exc.value.status == 409 and "needs confirmation" in exc.value.message
    assert plant.gait == "A"
    # The same check guards an override to a swim gait.
    with pytest.raises(CommandRefused):
        cmd(control, "override", lambda: control.modes.override("swim", expires_s=None,
                                                         confirm=False), lid)
    cmd(control, "mode", lambda: control.modes.switch_mode("swim", confirm=True), lid)
    assert plant.gait == "swim"
    cmd(control, "mode", lambda: control.modes.switch_mode("walk", confirm=False), lid)
    plant.terrain = "surf"
    cmd(control, "mode", lambda: control.modes.switch_mode("swim", confirm=False), lid)
    assert plant.gait == "swim" and control.control == "override"
    # Surf exit goes to the estimated terrain's gait (wet sand: D).
    plant.terrain = "wet_sand"
    cmd(control, "mode", lambda: control.modes.switch_mode("walk", confirm=False), lid)
    assert plant.gait == "D"
    # ... the pipeline's map, so tile (a hard floor like concrete) walks A; an estimate that
    # still says surf lands on wet sand's D.
    for terrain, gait in (("tile", "A"), ("surf", "D")):
        cmd(control, "mode", lambda: control.modes.switch_mode("swim", confirm=True), lid)
        plant.terrain = terrain
        cmd(control, "mode", lambda: control.modes.switch_mode("walk", confirm=False), lid)
        assert plant.gait == gait, terrain


def test_halt_is_accepted_without_the_lease_and_resume_restores_control(setup: Any) -> None:
    control, plant, _ = setup
    lid = lease(control, "alice")
    cmd(control, "override", lambda: control.modes.override("B", expires_s=None,
                                                           confirm=False), lid)
    msg = cmd(control, "halt", control.modes.halt, None, needs_lease=False, operator="bob")
    assert msg.accepted and msg.operator == "bob" and msg.to_state == "halted"
    assert plant.halts == 1 and control.control == "halted"
    with pytest.raises(CommandRefused) as exc:  # no override while halted
        cmd(control, "override", lambda: control.modes.override("C", expires_s=None, confirm=False),
            lid)
    assert exc.value.status == 409
    cmd(control, "resume", control.modes.resume, lid)
    assert control.control == "override" and plant.resumes == 1 and plant.gait == "B"
    with pytest.raises(CommandRefused):
        cmd(control, "resume", control.modes.resume, lid)


def test_armed_switch_fires_at_the_wave_trough_only(setup: Any) -> None:
    control, plant, _ = setup
    plant.terrain = "surf"
    lid = lease(control, "alice")
    cmd(control, "arm_wave_switch", lambda: control.modes.arm_wave_switch(
        "swim", confirm=False, operator="alice", reason="next trough"), lid)
    assert plant.gait == "A" and control.armed is not None
    assert control.on_wave_trough() is True
    assert plant.gait == "swim" and control.armed is None
    fired = plant.audits[-1]
    assert fired.command == "mode" and fired.operator == "alice" and fired.args["armed"]
    assert control.on_wave_trough() is False


def test_auto_decisions_apply_only_in_auto(setup: Any) -> None:
    control, plant, _ = setup
    assert control.auto_decision("C") and plant.gait == "C"
    lid = lease(control)
    cmd(control, "override", lambda: control.modes.override("B", expires_s=None,
                                                           confirm=False), lid)
    assert not control.auto_decision("D") and plant.gait == "B"


def test_refuse_audits_a_malformed_command_as_401_without_token(setup: Any) -> None:
    control, plant, _ = setup
    bad = Refused("invalid", "bad json")
    assert control.refuse("override", bad, token="secret").http_status == 422
    assert control.refuse("override", bad, token=None).http_status == 401
    assert [a.accepted for a in plant.audits] == [False]
    assert [a.code for a in plant.refused] == ["unauthenticated"]


def _feed(tracker: HeaveTracker, heave: Any, accel: Any, seconds: float) -> list[float]:
    troughs = []
    for i in range(int(seconds * 50)):
        t = i / 50
        if tracker.update(int(t * 1e9), accel(t), heave(t) if heave else None):
            troughs.append(t)
    return troughs


def test_heave_troughs_from_truth_are_at_the_wave_minima() -> None:
    period = 7.0
    troughs = _feed(HeaveTracker(), lambda t: 0.5 * math.sin(2 * math.pi * t / period),
                    lambda t: 9.81, 60)
    # sin minima at t = 0.75 * period + k * period; smoothing delays by a fraction of a second.
    assert len(troughs) >= 6
    for t in troughs:
        phase = (t / period) % 1.0
        assert abs(phase - 0.75) < 0.08, troughs


def test_heave_from_accelerometer_finds_troughs_and_flat_ground_finds_none() -> None:
    period, amp = 6.0, 0.5
    w = 2 * math.pi / period

    def accel(t: float) -> float:  # heave h = amp sin(wt) -> a = -amp w^2 sin(wt); strides
        return 9.81 - amp * w * w * math.sin(w * t) + 1.5 * math.sin(2 * math.pi * 1.7 * t)

    troughs = _feed(HeaveTracker(), None, accel, 90)
    late = [t for t in troughs if t > 30]
    assert len(late) >= 8
    for t in late:
        assert abs(((t / period) % 1.0) - 0.75) < 0.15, late
    flat = _feed(HeaveTracker(), None, lambda t: 9.81 + 1.5 * math.sin(2 * math.pi * 1.7 * t),
                 60)
    assert flat == []


COMMANDS = ("lease", "lease_force", "override", "override_swim", "auto", "mode_swim",
            "mode_walk", "arm", "disarm", "halt", "resume", "release", "tick")


def _apply(control: Control, plant: FakePlant, clock: FakeClock, op: str, token_ok: bool,
           lease_ok: bool, leases: list[str]) -> None:
    token = "secret" if token_ok else "bad"
    lid = leases[-1] if (lease_ok and leases) else "nope"
    actions: dict[str, Any] = {
        "override": ("override", lambda: control.modes.override("B", expires_s=2.0, confirm=False)),
        "override_swim": ("override", lambda: control.modes.override("swim", expires_s=None,
                                                               confirm=False)),
        "auto": ("auto", control.modes.to_auto),
        "mode_swim": ("mode", lambda: control.modes.switch_mode("swim", confirm=False)),
        "mode_walk": ("mode", lambda: control.modes.switch_mode("walk", confirm=False)),
        "arm": ("arm_wave_switch", lambda: control.modes.arm_wave_switch(
            "swim", confirm=True, operator="x", reason="")),
        "disarm": ("arm_wave_switch", control.modes.disarm),
        "halt": ("halt", control.modes.halt),
        "resume": ("resume", control.modes.resume),
        "release": ("release", control.release_lease),
    }
    if op == "tick":
        clock.advance(1.5)
        control.tick()
        return
    if op in ("lease", "lease_force"):
        force = op == "lease_force"
        name, fn = "lease", lambda: control.take_lease(
            "op", lease_id=None, force=force, reason="r" if force else "")
        needs = False
    else:
        name, fn = actions[op]
        needs = op != "halt"
    before = (control.describe(), control.control, control.modes.override_gait, control.armed,
              control.leases.lease, tuple(plant.applied), plant.halts, plant.resumes)
    n_audit = len(plant.audits) + control.refusals.total
    try:
        _, result = control.execute(name, fn, token=token, lease_id=lid, needs_lease=needs)
        if name == "lease":
            leases.append(result.lease_id)
    except CommandRefused as exc:
        after = (control.describe(), control.control, control.modes.override_gait,
                 control.armed, control.leases.lease, tuple(plant.applied), plant.halts,
                 plant.resumes)
        assert after == before, (op, exc.message)  # a refused command changes nothing
        if token == "secret":
            assert plant.audits[-1].accepted is False and plant.audits[-1].refusal
        else:  # kept apart from the operator's log, counted (and rate-limited)
            assert exc.code == "unauthenticated"
    else:
        assert plant.audits[-1].accepted is True
    # every command is audited exactly once (or counted, if refused for its token)
    assert len(plant.audits) + control.refusals.total == n_audit + 1


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(COMMANDS), st.booleans(), st.booleans()),
                max_size=25),
       st.sampled_from(["concrete", "surf", None]))
def test_random_command_sequences_keep_the_invariants(ops: list[tuple[str, bool, bool]],
                                                      terrain: str | None) -> None:
    plant, clock = FakePlant(), FakeClock()
    plant.terrain = terrain
    control = Control(plant, token="secret", lease_timeout_s=10.0, clock=clock)
    leases: list[str] = []
    for op, token_ok, lease_ok in ops:
        _apply(control, plant, clock, op, token_ok, lease_ok, leases)
        assert control.control in ("auto", "override", "halted")
        if control.control == "override":
            assert control.modes.override_gait == plant.gait
        if control.control == "auto":
            assert control.modes.override_gait is None
        if control.control == "halted":
            assert control.armed is None
        # Unconfirmed swim commands on land are always refused (the armed switch here is
        # confirmed but never fires: no trough comes).
        assert not (plant.gait == "swim" and terrain != "surf")


def test_walking_in_deep_water_needs_confirmation_and_is_audited(setup: Any) -> None:
    control, plant, _ = setup
    lid = lease(control)
    plant.terrain = "water"
    cmd(control, "mode", lambda: control.modes.switch_mode("swim", confirm=False), lid)
    assert plant.gait == "swim"
    with pytest.raises(CommandRefused) as exc:
        cmd(control, "mode", lambda: control.modes.switch_mode("walk", confirm=False), lid)
    assert exc.value.status == 409 and "deep water" in exc.value.message
    assert plant.gait == "swim"  # refused: nothing changed
    refused = plant.audits[-1]
    assert refused.command == "mode" and not refused.accepted and "deep water" in refused.refusal
    cmd(control, "mode", lambda: control.modes.switch_mode("walk", confirm=True), lid)
    assert CATALOGUE[plant.gait].mode == "walk" and plant.audits[-1].accepted
