"""Cross-gait matching of unnamed clusters from the cycles around gait switches."""

from __future__ import annotations

import numpy as np

from pipeline.clustering.cross_gait import match_clusters, switch_counts

S = 1_000_000_000


def _seq(stretches: list[tuple[str, list[int]]], gap_ns: int = 0) -> tuple[list, ...]:
    """Packets of 1 s each, back to back; ``gap_ns`` between stretches."""
    gaits, clusters, t0, t1 = [], [], [], []
    t = 0
    for gait, cs in stretches:
        for c in cs:
            gaits.append(gait)
            clusters.append(c)
            t0.append(t)
            t1.append(t + S)
            t += S
        t += gap_ns
    return gaits, clusters, t0, t1


def test_majority_of_three_cycles_either_side_is_counted() -> None:
    # B ends on 1,1,0 (majority 1), D starts on 0,0,1 (majority 0).
    counts, n, medium = switch_counts(*_seq([("B", [0, 0, 1, 1, 0]), ("D", [0, 0, 1, 1])]))
    assert n == 1 and medium == 0 and counts == {(("B", 1), ("D", 0)): 1}
    # Sides too far apart (a pause of 5 s): not the same ground for sure, not counted.
    counts, n, _ = switch_counts(*_seq([("B", [1]), ("D", [0])], gap_ns=5 * S))
    assert n == 0 and counts == {}


def test_a_switch_between_walking_and_swimming_is_a_change_of_ground_not_a_link() -> None:
    # Into the surf on D, swimming off, back to D, then D -> B on land: only D -> B counts.
    seq = _seq([("D", [1, 1, 1]), ("swim", [0, 0, 0]), ("D", [1, 1]), ("B", [0, 0])])
    counts, n, medium = switch_counts(*seq)
    assert (n, medium) == (1, 2) and counts == {(("D", 1), ("B", 0)): 1}
    m = match_clusters(counts, {"B": 1, "D": 2, "swim": 1}, switches=n, medium_changes=medium)
    assert m.to_dict()["medium_changes"] == 2 and all("swim" not in (lk.a[0], lk.b[0])
                                                      for lk in m.links)
    # Gaits outside the catalogue (another robot's names) have no known mode: counted.
    counts, n, medium = switch_counts(*_seq([("trot", [0, 0]), ("paddle", [1, 1])]))
    assert (n, medium) == (1, 0) and counts == {(("trot", 0), ("paddle", 1)): 1}
    # A side without clustered packets says nothing either way: not a medium change.
    _, n, medium = switch_counts(*_seq([("D", [1, 1]), ("swim", [-1, -1])]))
    assert (n, medium) == (0, 0)
    # Both of one mode (the two swim gaits): counted.
    _, n, medium = switch_counts(*_seq([("swim", [0]), ("swim_slow", [0])]))
    assert (n, medium) == (1, 0)


def test_hand_counted_matching_links_swapped_labels_with_confidence() -> None:
    # B's cluster 0 is D's cluster 1 and the other way round; one noisy switch.
    counts = {(("B", 0), ("D", 1)): 4, (("D", 1), ("B", 0)): 2,
              (("B", 1), ("D", 0)): 3, (("B", 1), ("D", 1)): 1}
    m = match_clusters(counts, {"B": 2, "D": 2}, switches=10)
    links = {(lk.a, lk.b): lk for lk in m.links}
    assert set(links) == {(("B", 0), ("D", 1)), (("B", 1), ("D", 0))}
    # (B0, D1): 6 agreeing; row B0 = 6, column D1 = 7 -> 6 / (6 + 7 - 6).
    assert np.isclose(links[(("B", 0), ("D", 1))].confidence, 6 / 7)
    assert np.isclose(links[(("B", 1), ("D", 0))].confidence, 3 / 4)
    assert sorted(map(sorted, m.groups)) == [[("B", 0), ("D", 1)], [("B", 1), ("D", 0)]]
    assert m.to_dict()["switches"] == 10


def test_weak_links_stay_separate_and_no_group_holds_one_gait_twice() -> None:
    # One switch only between B1 and D0: too little evidence; B2 has none: unmatched.
    counts = {(("B", 0), ("D", 0)): 5, (("B", 1), ("D", 1)): 1}
    m = match_clusters(counts, {"B": 3, "D": 2})
    assert [(lk.a, lk.b) for lk in m.links] == [(("B", 0), ("D", 0))]
    assert [("B", 1)] in m.groups and [("B", 2)] in m.groups and [("D", 1)] in m.groups
    assert any("needs 2" in r["why"] for r in m.rejected)
    # Three gaits whose links would close a loop onto two clusters of B: the weakest goes.
    counts = {(("B", 0), ("C", 0)): 6, (("C", 0), ("D", 0)): 5, (("D", 0), ("B", 1)): 4}
    m = match_clusters(counts, {"B": 2, "C": 1, "D": 1})
    assert sorted(m.groups[0]) == [("B", 0), ("C", 0), ("D", 0)]
    assert [("B", 1)] in m.groups
    assert any(r["why"] == "would join two clusters of one gait" for r in m.rejected)


def test_no_switches_means_everything_separate() -> None:
    m = match_clusters({}, {"B": 2, "D": 2})
    assert m.links == [] and len(m.groups) == 4
