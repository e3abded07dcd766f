"""Headline targets and the text summary, on hand-made headline numbers."""

from __future__ import annotations

from typing import Any

from backend.experiments.suite import format_headline, targets

TS = (1, 2, 3, 5, 10, 100)


def _h(ours: float = 0.05) -> dict[str, Any]:
    block = {1: 0.37, 2: 0.37, 3: 0.02, 5: 0.15, 10: 0.08, 100: 0.02}
    walked = {1: 0.62, 2: 0.62, 3: 0.66, 5: 0.30, 10: 0.15, 100: 0.04}
    online = {1: 0.12, 2: 0.50, 3: 0.33, 5: 0.20, 10: 0.11, 100: 0.03}
    return {
        "seed": 0, "quick": True,
        "four_terrain_accuracy": 0.95, "four_terrain_baselines": {"kmeans": 0.9, "gmm": 0.96},
        "two_class_accuracy_best_fc": 0.91, "two_class_best_fc_hz": 1.332,
        "gait_choice_error": {"thesis_block": block, "thesis_block_walked": walked,
                              "thesis": online, "ours": {t: ours for t in TS}},
        "gait_choice_error_random_phase": {"thesis_block": block, "thesis_block_walked": walked,
                                           "thesis": online, "ours": {t: ours for t in TS}},
        "decision_latency_cycles": {"thesis": 2.0, "ours": 1.0},
        "courses": {"beach": {"fixed A": {"time_s": 100.0, "energy_j": 900.0},
                              "fixed D": {"time_s": 90.0, "energy_j": 1000.0},
                              "ours": {"time_s": 85.0, "energy_j": 880.0},
                              "oracle": {"time_s": 80.0, "energy_j": 850.0}}},
        "courses_vs_oracle": {"beach": {"ours": {"time": 85 / 80, "energy": 880 / 850}}},
    }


def _met(rows: list[dict[str, Any]]) -> dict[str, bool]:
    return {r["target"]: r["met"] for r in rows}


def test_targets_judge_each_number() -> None:
    met = _met(targets(_h(ours=0.01)))
    assert met["four-terrain accuracy at 1.332 Hz >= 92 %"]
    assert not met["four-terrain accuracy not below k-means and GMM"]  # GMM 96 % > 95 %
    assert met["two-class accuracy at the best fc >= 90 %"]
    assert met["thesis's rule: error falls with Ts and fails when Ts < DPs"]
    assert met["ours <= the thesis's rule on line (last DPs packets) at every Ts"]
    assert met["ours <= the thesis's rule in blocks of DPs as walked at every Ts"]
    assert met["ours <= the thesis's published block labelling at every Ts (random phase)"]
    assert met["ours <= half the thesis's rule at Ts = 2"]
    assert met["median decision latency: ours <= 1.5 cycles, thesis's rule >= 2"]
    assert met["beach: ours within 10 % of the oracle's time and energy"]
    assert met["beach: ours (speed utility) is faster than the fastest fixed gait"]


def test_energy_utility_targets_use_the_energy_oracle() -> None:
    h = _h()
    h["courses"]["beach"]["ours energy"] = {"time_s": 95.0, "energy_j": 905.0,
                                            "utility": "energy"}
    h["courses_vs_oracle"]["beach"]["ours energy"] = {"time": 95 / 92, "energy": 905 / 840}
    rows = {r["target"]: r for r in targets(h)}
    near = rows["beach, energy utility: ours within 10 % of the energy oracle's time and "
                "energy"]
    assert near["met"] and near["measured"] == "time x1.033, energy x1.077"
    frugal = rows["beach, energy utility: ours uses less energy than the most frugal fixed "
                  "gait"]
    assert (not frugal["met"]) and "fixed A 900 J" in frugal["measured"]
    h["courses"]["beach"]["ours energy"]["energy_j"] = 899.0
    assert _met(targets(h))["beach, energy utility: ours uses less energy than the most "
                            "frugal fixed gait"]
    text = format_headline(h)
    assert "(optimises energy)" in text and "ours energy vs the energy oracle" in text


def test_targets_report_what_is_not_met() -> None:
    rows = {r["target"]: r for r in targets(_h(ours=0.05))}
    # worse than the published block labelling at Ts = 3 and 100: shown, not a target
    ref = next(r for t, r in rows.items() if t.startswith("the thesis's published block"))
    assert ref["met"] is None
    assert ref["measured"] == "ours worse at Ts 3 (5.0 % vs 2.0 %), 100 (5.0 % vs 2.0 %)"
    online = rows["ours <= the thesis's rule on line (last DPs packets) at every Ts"]
    assert not online["met"] and "+2.0 points" in online["measured"]  # Ts 100: 5 vs 3 %
    assert not rows["ours <= the thesis's published block labelling at every Ts (random "
                    "phase)"]["met"]


def test_format_headline_lists_targets() -> None:
    h = _h()
    h["targets"] = targets(h)
    text = format_headline(h)
    assert "[NOT MET]" in text and "[met]" in text and "course beach" in text
    assert "[reference] the thesis's published block labelling" in text
