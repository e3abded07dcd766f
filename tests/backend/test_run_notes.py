"""The notes of a headless run's summary (backend/live/run_notes.py)."""

from __future__ import annotations

from backend.live.run_notes import run_notes


def test_missing_classifiers_name_walked_gaits_but_never_halt() -> None:
    notes = run_notes({"no_classifier": 7}, packets_seen=7, packets="cycle",
                      walked=["B", "halt", "D", "halt"], trained={"B"})
    assert notes[1].startswith("the model has no classifier for gait D (it has B): 7 "), notes


def test_several_missing_gaits_are_named_in_the_order_walked() -> None:
    notes = run_notes({"no_classifier": 3}, packets_seen=3, packets="cycle",
                      walked=["halt", "D", "A"], trained={"B"})
    assert notes[1].startswith("the model has no classifier for gaits D, A (it has B)"), notes
    assert notes[1].endswith("train the model on logs of those gaits")


def test_a_model_that_does_not_say_what_it_has_names_no_gait() -> None:
    notes = run_notes({"no_classifier": 2}, packets_seen=2, packets="cycle",
                      walked=["halt", "D"], trained=None)
    assert notes[1].startswith("the model has no classifier for a walked gait: 2 "), notes


def test_no_packet_at_all_says_why_by_packet_kind() -> None:
    assert run_notes({}, packets_seen=0, packets="window", walked=["B"], trained={"B"}) == [
        "no time window was complete (the run is shorter than one window)"]
    (still,) = run_notes({}, packets_seen=0, packets="cycle", walked=["halt"], trained={"B"},
                         leg_turned=False)
    assert "the reference leg's angle never changed" in still
    (short,) = run_notes({}, packets_seen=0, packets="cycle", walked=["B"], trained={"B"},
                         leg_turned=True)
    assert "shorter than one leg cycle" in short
