"""Which unnamed cluster of one gait is the same ground as a cluster of another gait.

Each gait is clustered on its own (its packets lie elsewhere in feature space), so without
labels "terrain 2" under gait B and "terrain 1" under gait D are unrelated names. A recorded
gait switch links them: the last cycles before the switch and the first after it are, usually,
on the same ground (the robot switched because of the ground, or the operator did, but the
ground did not change in that second). Counting, per pair of gaits, how often cluster i of
one is followed or preceded across a switch by cluster j of the other gives a co-occurrence
matrix; a maximum-weight bipartite matching of it (``scipy.optimize.linear_sum_assignment``)
links each cluster to at most one of the other gait, and only links with enough switches and a
high enough confidence are kept. Links join clusters into groups of "the same ground" (never
two clusters of one gait); everything unmatched stays separate.

A switch between a walking and a swimming gait (catalogue modes, ``pipeline.gaits``) is not
counted: the robot walks into the surf and swims off in deeper water, so the two sides are on
different ground by construction (on a simulated beach run, the one link such switches made
joined surf under gait D with water under swim). Gaits outside the catalogue have no known
mode and are counted.

Confidence of a link (i, j) with count ``M[i, j]``: the share of the switches touching either
cluster that agree with it, ``M[i, j] / (row_i + col_j - M[i, j])`` (1 when every switch out
of i lands in j and every switch into j comes from i).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from pipeline.gaits import CATALOGUE

# A cluster of one gait: (gait, cluster index).
Node = tuple[str, int]

WINDOW = 3                       # cycles either side of a switch whose majority is taken
MAX_GAP_NS = 3_000_000_000       # a switch whose two sides are further apart is not counted
MIN_SWITCHES = 2                 # a link needs at least this many agreeing switches
MIN_CONFIDENCE = 0.5
# Walking or swimming, per catalogue gait: a switch between the two is a change of ground.
MODES: dict[str, str] = {name: g.mode for name, g in CATALOGUE.items()}


@dataclass(frozen=True)
class Link:
    """Cluster ``a`` and cluster ``b`` (of another gait) are the same ground."""

    a: Node
    b: Node
    switches: int          # switches that agree with the link
    confidence: float      # see the module docstring

    def to_dict(self) -> dict[str, Any]:
        return {"a": {"gait": self.a[0], "cluster": self.a[1]},
                "b": {"gait": self.b[0], "cluster": self.b[1]},
                "switches": self.switches, "confidence": round(self.confidence, 4)}


@dataclass
class CrossGaitMatch:
    """The links kept, the groups of same-ground clusters they make, and what was counted."""

    links: list[Link] = field(default_factory=list)
    groups: list[list[Node]] = field(default_factory=list)   # every cluster, in one group
    switches: int = 0                                          # gait switches counted
    medium_changes: int = 0              # walk <-> swim switches, not counted (see above)
    rejected: list[dict[str, Any]] = field(default_factory=list)

    def group_of(self, node: Node) -> list[Node]:
        for g in self.groups:
            if node in g:
                return g
        return [node]

    def to_dict(self) -> dict[str, Any]:
        return {
            "criterion": (f"per pair of gaits, the majority cluster of the last {WINDOW} "
                          f"cycles before each gait switch and of the first {WINDOW} after it "
                          "(sides at most "
                          f"{MAX_GAP_NS / 1e9:g} s apart) counted; maximum-weight bipartite "
                          f"matching of the counts; a link kept with >= {MIN_SWITCHES} "
                          f"switches and confidence >= {MIN_CONFIDENCE}; a switch between "
                          "walking and swimming is not counted (the ground changed there)"),
            "switches": self.switches,
            "medium_changes": self.medium_changes,
            "links": [lk.to_dict() for lk in self.links],
            "groups": [[{"gait": g, "cluster": c} for g, c in grp] for grp in self.groups],
            "rejected": list(self.rejected),
        }


def switch_counts(
    gaits: Sequence[str],
    clusters: Sequence[int],
    t_start_ns: Sequence[int],
    t_end_ns: Sequence[int],
    *,
    window: int = WINDOW,
    max_gap_ns: int = MAX_GAP_NS,
    modes: Mapping[str, str] = MODES,
) -> tuple[dict[tuple[Node, Node], int], int, int]:
    """Co-occurrence of clusters across the gait switches of one recording.

    Parameters
    ----------
    gaits, clusters, t_start_ns, t_end_ns : sequences, length n
        Per packet in time order: its gait, its cluster in that gait's classifier (-1: none)
        and its span (ns).
    modes : mapping
        Gait name -> "walk" or "swim"; a switch between two gaits of known, different modes
        is not counted.

    Returns
    -------
    (counts, n_switches, n_medium_changes)
        ``counts[(before, after)]`` switches from cluster ``before`` to cluster ``after``
        (nodes of different gaits), how many switches were counted, and how many were left
        out as a change between walking and swimming.
    """
    n = len(gaits)
    counts: dict[tuple[Node, Node], int] = {}
    switches = medium = 0
    # Stretches of one gait: [start, stop) indices.
    bounds = [0] + [i for i in range(1, n) if gaits[i] != gaits[i - 1]] + [n]
    for k in range(1, len(bounds) - 1):
        lo, mid, hi = bounds[k - 1], bounds[k], bounds[k + 1]
        if int(t_start_ns[mid]) - int(t_end_ns[mid - 1]) > max_gap_ns:
            continue
        before = [c for c in clusters[max(lo, mid - window):mid] if c >= 0]
        after = [c for c in clusters[mid:min(hi, mid + window)] if c >= 0]
        if not before or not after:
            continue
        was, now = modes.get(str(gaits[mid - 1])), modes.get(str(gaits[mid]))
        if was is not None and now is not None and was != now:
            medium += 1
            continue
        a = (str(gaits[mid - 1]), int(np.bincount(before).argmax()))
        b = (str(gaits[mid]), int(np.bincount(after).argmax()))
        counts[(a, b)] = counts.get((a, b), 0) + 1
        switches += 1
    return counts, switches, medium


def match_clusters(
    counts: dict[tuple[Node, Node], int],
    n_clusters: dict[str, int],
    *,
    switches: int = 0,
    medium_changes: int = 0,
    min_switches: int = MIN_SWITCHES,
    min_confidence: float = MIN_CONFIDENCE,
) -> CrossGaitMatch:
    """Links between clusters of different gaits from switch co-occurrence counts.

    ``n_clusters[gait]`` is the number of clusters of each trained gait; counts of gaits not
    in it are ignored. Per pair of gaits the counts (both directions) are matched by maximum
    weight; then links are joined into groups in order of confidence, skipping a link that
    would put two clusters of one gait into one group (it is listed in ``rejected``).
    """
    gaits = sorted(n_clusters)
    candidates: list[Link] = []
    rejected: list[dict[str, Any]] = []
    for x, ga in enumerate(gaits):
        for gb in gaits[x + 1:]:
            M = np.zeros((n_clusters[ga], n_clusters[gb]))
            for ((g1, c1), (g2, c2)), v in counts.items():
                if (g1, g2) == (ga, gb) and c1 < M.shape[0] and c2 < M.shape[1]:
                    M[c1, c2] += v
                elif (g1, g2) == (gb, ga) and c2 < M.shape[0] and c1 < M.shape[1]:
                    M[c2, c1] += v
            if not M.any():
                continue
            rows, cols = linear_sum_assignment(M, maximize=True)
            for i, j in zip(rows.tolist(), cols.tolist(), strict=True):
                m = float(M[i, j])
                if m <= 0:
                    continue
                conf = m / (M[i].sum() + M[:, j].sum() - m)
                link = Link((ga, i), (gb, j), int(m), float(conf))
                if m < min_switches or conf < min_confidence:
                    rejected.append({**link.to_dict(), "why": (
                        f"{int(m)} switch(es), needs {min_switches}" if m < min_switches
                        else f"confidence {conf:.2f} < {min_confidence}")})
                else:
                    candidates.append(link)
    parent: dict[Node, Node] = {(g, c): (g, c) for g in gaits for c in range(n_clusters[g])}

    def root(v: Node) -> Node:
        while parent[v] != v:
            parent[v] = parent[parent[v]]
            v = parent[v]
        return v

    def members(r: Node) -> set[str]:
        return {v[0] for v in parent if root(v) == r}

    kept: list[Link] = []
    for link in sorted(candidates, key=lambda lk: (-lk.confidence, -lk.switches, lk.a, lk.b)):
        ra, rb = root(link.a), root(link.b)
        if ra == rb:
            kept.append(link)
            continue
        if members(ra) & members(rb):
            rejected.append({**link.to_dict(), "why": "would join two clusters of one gait"})
            continue
        parent[rb] = ra
        kept.append(link)
    by_root: dict[Node, list[Node]] = {}
    for node in sorted(parent):
        by_root.setdefault(root(node), []).append(node)
    groups = sorted(by_root.values(), key=lambda grp: (-len(grp), grp))
    return CrossGaitMatch(links=kept, groups=groups, switches=switches,
                          medium_changes=medium_changes, rejected=rejected)
