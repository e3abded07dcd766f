"""Decision methods over a packet sequence and their scores: hand-computed small cases."""

from __future__ import annotations

import numpy as np
import pytest

from backend.experiments import decide


def _proba(labels: list[int], p: float = 0.99) -> np.ndarray:
    out = np.full((len(labels), 2), 1 - p)
    out[np.arange(len(labels)), labels] = p
    return out


def test_block_rule_labels_each_block_with_its_majority() -> None:
    # blocks [0 0 1] [1 1 0] [1]: majorities 0, 1, 1
    got = decide.decide("thesis_block", _proba([0, 0, 1, 1, 1, 0, 1]), dps=3)
    assert got.tolist() == [0, 0, 0, 1, 1, 1, 1]


def test_block_rule_as_walked_holds_each_block_until_the_next_is_complete() -> None:
    # same blocks: block [0 0 1] is decided (0) after packet 2 and holds for packets 2-4,
    # block [1 1 0] (1) from packet 5; the trailing partial block never completes
    got = decide.decide("thesis_block_walked", _proba([0, 0, 1, 1, 1, 0, 1]), dps=3)
    assert got.tolist() == [-1, -1, 0, 0, 0, 1, 1]
    # changes every 3 packets on the block boundaries, every label right: each block's
    # decision comes after its last packet, so the next block's first two are walked wrong
    truth = np.array([0, 0, 0, 1, 1, 1, 0, 0, 0])
    walked = decide.decide("thesis_block_walked", _proba(truth.tolist()), dps=3)
    assert walked.tolist() == [-1, -1, 0, 0, 0, 1, 1, 1, 0]
    assert decide.error_rate(truth, walked) == pytest.approx(6 / 9)
    assert decide.error_rate(truth, decide.decide("thesis_block", _proba(truth.tolist()))) == 0


def test_online_rule_waits_for_a_full_window_then_follows_the_majority() -> None:
    got = decide.decide("thesis", _proba([0, 0, 1, 1, 1, 0]), dps=3)
    # undecided (-1) for the first two packets, then majority of the last three
    assert got.tolist() == [-1, -1, 0, 1, 1, 1]


def test_filter_switches_on_the_first_confident_packet() -> None:
    got = decide.decide("ours", _proba([0] * 10 + [1] * 5, p=0.999))
    assert got[9] == 0 and got[10] == 1


def test_unknown_method_names_the_valid_ones() -> None:
    with pytest.raises(ValueError, match="thesis_block"):
        decide.decide("vote", _proba([0, 1]))


def test_error_rate_and_latency() -> None:
    truth = np.array([0, 0, 0, 1, 1, 1, 1, 0, 0])
    decided = np.array([0, 0, 0, 0, 1, 1, 1, 1, 1])
    assert decide.error_rate(truth, decided) == pytest.approx(3 / 9)
    # change at 3: named at packet 4 -> 2 cycles; change at 7: never named (2 packets) -> 3
    assert decide.latencies(truth, decided).tolist() == [2.0, 3.0]


def test_error_rate_rejects_mismatched_shapes() -> None:
    with pytest.raises(ValueError, match="shape"):
        decide.error_rate(np.zeros(3), np.zeros(4))
