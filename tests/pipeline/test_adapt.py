"""Gait map, value of switch (Table 5-2), dwell and the decision explanation."""

from __future__ import annotations

import pytest

from pipeline.adapt import (
    FORCED_VALUE,
    GaitSwitcher,
    UtilityTable,
    utility,
    value_of_switch,
)
from pipeline.config import DEFAULT_GAIT_MAP
from pipeline.gaits import get_gait


def _decide(sw: GaitSwitcher, terrain: str, current: str, cycles: int = 10, auto: bool = True):
    return sw.decide(
        terrain,
        0.95,
        strategy="bayes",
        packets_used=2,
        current_gait=current,
        cycles_since_switch=cycles,
        auto=auto,
    )


def test_table_5_2_value_of_switch() -> None:
    b, d = get_gait("B"), get_gait("D")
    assert utility(b, "grass") == pytest.approx(0.816)
    assert utility(d, "grass") == pytest.approx(0.717)
    assert utility(b, "wet_sand") == pytest.approx(0.516)
    assert utility(d, "wet_sand") == pytest.approx(0.666)
    # Grass, walking D: B is worth 0.816 / 0.717 = 1.138; wet sand, walking B: 1.290.
    assert value_of_switch(utility(b, "grass"), utility(d, "grass")) == pytest.approx(
        1.138, abs=5e-4
    )
    assert value_of_switch(utility(d, "wet_sand"), utility(b, "wet_sand")) == pytest.approx(
        1.290, abs=1e-3
    )  # thesis truncates 1.2907


def test_interpolates_gaits_between_calibrated_settings() -> None:
    # Gait A runs at (1.332 + 1.703) / 2: halfway between the concrete speeds 0.64 and 0.90.
    assert utility(get_gait("A"), "concrete") == pytest.approx((0.64 + 0.90) / 2)
    # Gait C at (1.703 + 2.05) / 2 on dry sand: halfway between 52 and 65 J/m.
    assert utility(get_gait("C"), "dry_sand", kind="energy") == pytest.approx(1 / 58.5)
    # tile walks like concrete.
    assert utility(get_gait("B"), "tile") == utility(get_gait("B"), "concrete")


def test_energy_and_tradeoff_utilities() -> None:
    b, d = get_gait("B"), get_gait("D")
    # Energy: lower is better, so the value is the inverse ratio 46 / 38 on wet sand.
    v = value_of_switch(
        utility(d, "wet_sand", kind="energy"), utility(b, "wet_sand", kind="energy")
    )
    assert v == pytest.approx(46.0 / 38.0)
    # Trade-off w = 0.5: sqrt(speed ratio x inverse energy ratio).
    v = value_of_switch(
        utility(d, "wet_sand", kind="tradeoff"), utility(b, "wet_sand", kind="tradeoff")
    )
    assert v == pytest.approx(((0.666 / 0.516) * (46.0 / 38.0)) ** 0.5)
    # w = 1 is pure speed; w = 0 pure energy.
    assert utility(d, "grass", kind="tradeoff", weight=1.0) == pytest.approx(0.717)
    assert utility(d, "grass", kind="tradeoff", weight=0.0) == pytest.approx(1 / 49.0)
    with pytest.raises(ValueError, match="utility kind"):
        utility(d, "grass", kind="joy")


def test_water_forces_swim_and_land_forces_walking() -> None:
    sw = GaitSwitcher(DEFAULT_GAIT_MAP)
    into_water = _decide(sw, "water", "D")
    assert into_water.switched and into_water.chosen_gait == "swim"
    assert into_water.explanation.value == FORCED_VALUE
    assert "cannot move" in into_water.explanation.reason
    out_of_surf = _decide(sw, "wet_sand", "swim")
    assert out_of_surf.switched and out_of_surf.chosen_gait == "D"
    assert value_of_switch(0.0, 0.0) == 0.0


def test_switch_and_explanation_fields() -> None:
    sw = GaitSwitcher(DEFAULT_GAIT_MAP, switch_threshold=1.1, min_dwell_cycles=2)
    dec = _decide(sw, "grass", "D")
    assert dec.switched and dec.current_gait == "D" and dec.chosen_gait == "B"
    ex = dec.explanation
    assert ex.terrain == "grass" and ex.confidence == 0.95 and ex.strategy == "bayes"
    assert ex.packets_used == 2 and ex.utility == "speed" and ex.threshold == 1.1
    assert ex.value == pytest.approx(0.816 / 0.717)
    assert "1.1" in ex.rule and "ground speed" in ex.rule
    assert ex.reason.startswith("switched D -> B") and "1.138" in ex.reason
    alts = {a.gait: a for a in ex.alternatives}
    assert set(alts) == {"A", "B", "C", "D", "swim"}
    assert alts["B"].utility == pytest.approx(0.816) and alts["D"].value == pytest.approx(1.0)
    assert alts["swim"].utility == 0.0


def test_below_threshold_keeps_gait() -> None:
    sw = GaitSwitcher(DEFAULT_GAIT_MAP, switch_threshold=1.2)
    dec = _decide(sw, "grass", "D")  # 1.138 < 1.2
    assert not dec.switched and dec.chosen_gait == "D"
    assert (
        dec.explanation.reason.startswith("kept D") and "< threshold 1.2" in dec.explanation.reason
    )
    same = _decide(sw, "grass", "B")
    assert not same.switched and "already the mapped gait" in same.explanation.reason
    assert same.explanation.value == 1.0


def test_unmapped_terrain_and_operator_hold() -> None:
    sw = GaitSwitcher({"grass": "B"})
    dec = _decide(sw, "lava", "D")
    assert not dec.switched and "no gait is mapped" in dec.explanation.reason
    held = _decide(GaitSwitcher(DEFAULT_GAIT_MAP), "grass", "D", auto=False)
    assert not held.switched and held.chosen_gait == "D"
    assert "operator" in held.explanation.reason and "B" in held.explanation.reason
    # The console shows what the pipeline wants while the operator holds the gait.
    assert held.explanation.wanted_gait == "B"
    # Not worth a switch (A on concrete is slower than B by speed): it wants what it has.
    kept = _decide(GaitSwitcher(DEFAULT_GAIT_MAP), "concrete", "B")
    assert not kept.switched and kept.explanation.wanted_gait == "B"
    assert _decide(GaitSwitcher(DEFAULT_GAIT_MAP), "grass", "D").explanation.wanted_gait == "B"


def test_dwell_prevents_chatter() -> None:
    """A boundary that flickers grass / wet sand every packet: without dwell the gait would
    switch every packet; with a 3-cycle dwell it switches at most every third."""
    sw = GaitSwitcher(DEFAULT_GAIT_MAP, switch_threshold=1.05, min_dwell_cycles=3)
    free = GaitSwitcher(DEFAULT_GAIT_MAP, switch_threshold=1.05, min_dwell_cycles=0)
    for switcher, at_most in ((free, 20), (sw, 7)):
        gait, since, switches, last = "B", 10, [], -10
        for i in range(20):
            terrain = "wet_sand" if i % 2 == 0 else "grass"
            dec = _decide(switcher, terrain, gait, cycles=since)
            since += 1
            if dec.switched:
                gait, since = dec.chosen_gait, 0
                switches.append(i)
                assert i - last >= switcher.min_dwell_cycles
                last = i
        assert len(switches) <= at_most
        if switcher is free:
            assert len(switches) == 20
    blocked = _decide(sw, "grass", "D", cycles=1)
    assert not blocked.switched and "1 of 3 dwell cycles" in blocked.explanation.reason


def test_utility_table_validation_and_calibration_input() -> None:
    with pytest.raises(ValueError, match="increasing"):
        UtilityTable(fc_hz=(2.0, 1.0))
    with pytest.raises(ValueError, match="positive"):
        UtilityTable(fc_hz=(1.0, 2.0), speed_mps={"grass": (0.5, -1.0)}, energy_per_metre_j={})
    table = UtilityTable.from_calibration(
        {"fc_hz": [1.0, 2.0], "grass": [0.5, 1.0], "source": "test"},
        {"fc_hz": [1.0, 2.0], "grass": [40.0, 50.0]},
    )
    assert table.speed(get_gait("B"), "grass") == pytest.approx(0.5 + 0.5 * 0.703)
    assert table.speed(get_gait("B"), "dry_sand") is None
    # A terrain without a table gives a walking gait utility 0: no reason to prefer it.
    assert utility(get_gait("B"), "dry_sand", table=table) == 0.0
    with pytest.raises(ValueError, match="share fc_hz"):
        UtilityTable.from_calibration({"fc_hz": [1.0]}, {"fc_hz": [2.0]})
    with pytest.raises(ValueError, match="catalogue gait"):
        GaitSwitcher({"grass": "Z"})


def test_never_switches_into_a_gait_without_a_classifier() -> None:
    sw = GaitSwitcher(DEFAULT_GAIT_MAP, allowed={"B", "D"})
    dec = _decide(sw, "dry_sand", "B")  # mapped gait C: 0.535 / 0.47 = 1.138, but no classifier
    assert not dec.switched and dec.chosen_gait == "B"
    assert "no trained classifier for C" in dec.explanation.reason
    assert _decide(sw, "wet_sand", "B").switched


# ---------------------------------------------------------------- the "expected" rule


def _expected(terrain: str, current: str, belief: dict[str, float] | None,
              *, utility_kind: str = "speed", cycles: int = 10):
    sw = GaitSwitcher(DEFAULT_GAIT_MAP, utility=utility_kind, rule="expected")
    return sw.decide(terrain, 0.9, strategy="bayes", packets_used=2, current_gait=current,
                     cycles_since_switch=cycles, posteriors=belief)


def test_expected_rule_switches_to_the_fastest_gait_on_a_certain_terrain() -> None:
    # Dry sand, walking B: Table 5-1 maps C (0.535 / 0.47 = 1.138), but D walks it
    # fastest: 0.60 / 0.47 = 1.277 >= 1.05.
    dec = _expected("dry_sand", "B", {"dry_sand": 1.0})
    assert dec.switched and dec.chosen_gait == "D"
    assert dec.explanation.value == pytest.approx(0.60 / 0.47)
    assert "expected utility" in dec.explanation.rule
    # The map rule on the same input goes to Table 5-1's C.
    m = GaitSwitcher(DEFAULT_GAIT_MAP, rule="map").decide(
        "dry_sand", 0.9, strategy="bayes", packets_used=2, current_gait="B",
        cycles_since_switch=10, posteriors={"dry_sand": 1.0})
    assert m.chosen_gait == "C"


def test_expected_rule_holds_when_the_expected_gain_is_below_the_threshold() -> None:
    # Filter 0.64 grass / 0.36 wet sand, walking D. The arg-max terrain's gait B would be
    # 0.816 / 0.717 = 1.138x D on grass, but in expectation
    #   EU(B) = 0.64 * 0.816 + 0.36 * 0.516 = 0.70800
    #   EU(C) = 0.64 * 0.7665 + 0.36 * 0.591 = 0.70332
    #   EU(D) = 0.64 * 0.717 + 0.36 * 0.666 = 0.69864
    # so the best gait gains only 0.708 / 0.69864 = 1.0134 < 1.05: D is kept.
    dec = _expected("grass", "D", {"grass": 0.64, "wet_sand": 0.36})
    assert not dec.switched and dec.chosen_gait == "D"
    assert dec.explanation.value == pytest.approx(0.708 / 0.69864)
    assert dec.explanation.wanted_gait == "D"
    alts = {a.gait: a.utility for a in dec.explanation.alternatives}
    assert alts["B"] == pytest.approx(0.708)
    assert alts["C"] == pytest.approx(0.70332)
    assert alts["D"] == pytest.approx(0.69864)
    assert "kept D" in dec.explanation.reason and "1.013" in dec.explanation.reason
    # Surer of grass (0.9 / 0.1): EU(B) = 0.786, EU(D) = 0.7119, 1.104 >= 1.05: switch.
    dec = _expected("grass", "D", {"grass": 0.9, "wet_sand": 0.1})
    assert dec.switched and dec.chosen_gait == "B"
    assert dec.explanation.value == pytest.approx(0.786 / 0.7119)


def test_expected_rule_energy_and_dwell() -> None:
    # Energy, 0.5 dry sand / 0.5 wet sand, walking B: EU = 1 / (J/m) averaged:
    # B 0.5 / 52 + 0.5 / 46 = 0.020485, D 0.5 / 65 + 0.5 / 38 = 0.020850: 1.018 < 1.05.
    dec = _expected("wet_sand", "B", {"dry_sand": 0.5, "wet_sand": 0.5}, utility_kind="energy")
    assert not dec.switched
    assert dec.explanation.value == pytest.approx((0.5 / 65 + 0.5 / 38) / (0.5 / 52 + 0.5 / 46))
    # Sure of wet sand: D (38 J/m) over B (46 J/m) is 1.21 — but not within the dwell.
    dec = _expected("wet_sand", "B", {"wet_sand": 1.0}, utility_kind="energy", cycles=1)
    assert not dec.switched and dec.explanation.wanted_gait == "D"
    assert "dwell" in dec.explanation.reason


def test_expected_rule_takes_walk_or_swim_from_the_identified_terrain() -> None:
    # A swim gait's utility (1, the only way to move) is not on a walking gait's scale:
    # the identified terrain says swim or walk, the expectation picks the gait within it.
    dec = _expected("surf", "D", {"surf": 0.7, "wet_sand": 0.3})
    assert dec.switched and dec.chosen_gait == "swim"
    assert dec.explanation.value == FORCED_VALUE
    dec = _expected("wet_sand", "swim", {"wet_sand": 0.55, "surf": 0.45})
    assert dec.switched and dec.chosen_gait == "D"
    # A 3 % chance of surf does not make a walking robot swim.
    dec = _expected("grass", "B", {"grass": 0.97, "surf": 0.03})
    assert not dec.switched and dec.chosen_gait == "B"


def test_expected_rule_without_a_posterior_takes_the_terrain_as_certain() -> None:
    for belief in (None, {}, {"grass": float("nan")}):
        dec = _expected("concrete", "A", belief)
        # B walks concrete fastest: 0.90 / 0.77.
        assert dec.switched and dec.chosen_gait == "B"
    with pytest.raises(ValueError, match="rule must be one of"):
        GaitSwitcher(DEFAULT_GAIT_MAP, rule="greedy")


def test_unknown_terrain_holds_the_gait_unless_it_cannot_move_on_the_nearest_terrain() -> None:
    why = "3 of the last 3 packets fit no trained terrain"
    for rule in ("map", "expected"):
        sw = GaitSwitcher(DEFAULT_GAIT_MAP, rule=rule)

        def unknown(nearest: str, current: str, sw: GaitSwitcher = sw):
            return sw.decide_unknown(why, nearest=nearest, confidence=0.9, strategy="bayes",
                                     packets_used=3, current_gait=current,
                                     cycles_since_switch=10)

        # Walking B on ground that looks like no trained terrain, nearest grass: held.
        dec = unknown("grass", "B")
        assert not dec.switched and dec.chosen_gait == "B"
        assert dec.explanation.terrain == "unknown"
        # Swimming where the nearest trained terrain is wet sand: swim cannot move there,
        # so holding it would strand the robot; it walks (D, the wet-sand gait).
        dec = unknown("wet_sand", "swim")
        assert dec.switched and dec.chosen_gait == "D"
        assert dec.explanation.value == FORCED_VALUE
        assert "cannot move on" in dec.explanation.reason
        assert why in dec.explanation.reason
        # Walking where the nearest is surf: swim.
        dec = unknown("surf", "D")
        assert dec.switched and dec.chosen_gait == "swim"


def test_expected_rule_on_unknown_terrain_holds_the_gait_unless_it_cannot_move() -> None:
    why = "the mean of the last 5 packets lies off every trained terrain"
    names = ("concrete", "grass", "dry_sand", "wet_sand", "surf", "water")
    post = {t: (1.0 if t == "grass" else 0.0) for t in names}  # the name is not trusted

    def unknown(current: str, kind: str, nearest: str = "grass", safe: str = ""):
        sw = GaitSwitcher(DEFAULT_GAIT_MAP, utility=kind, rule="expected")
        return sw.decide_unknown(why, nearest=nearest, confidence=1.0, strategy="bayes",
                                 packets_used=3, current_gait=current, cycles_since_switch=10,
                                 posteriors=post, safe_gait=safe)

    # From A or D, whatever the utility: the gait is held (the rule walked D from A for
    # speed and B from D for energy over a flat belief before), and the reason says so.
    for current in ("A", "D"):
        for kind in ("speed", "energy"):
            dec = unknown(current, kind)
            assert not dec.switched and dec.chosen_gait == current
            assert dec.explanation.terrain == "unknown"
            assert f"kept {current}: unknown terrain" in dec.explanation.reason
            assert "hold the gait" in dec.explanation.rule
    # A safe gait is walked.
    dec = unknown("D", "speed", safe="A")
    assert dec.switched and dec.chosen_gait == "A"
    # Walking where the nearest terrain is surf: the robot cannot move, so swim.
    dec = unknown("D", "speed", nearest="surf")
    assert dec.switched and dec.chosen_gait == "swim"
