"""The one grid aligner of import-ros2 and the live link (backend/sources/align.py)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from backend.sources.align import GridAligner, StreamSpec, _kernels, _loop_kernels, align_arrays
from pipeline.gaits import wrap_angle

MS = 1_000_000


def test_linear_interpolation_by_hand() -> None:
    a = GridAligner([StreamSpec("x", 1)], period_ns=20 * MS)
    assert a.push("x", 0, [0.0]) is None
    assert [g for g, _ in a.ready()] == [0]  # a message exactly on the grid point
    assert a.push("x", 30 * MS, [3.0]) is None
    rows = a.ready()
    assert [g for g, _ in rows] == [20 * MS]  # 0 was handed out by the first ready()
    assert rows[0][1]["x"][0] == pytest.approx(2.0)


def test_grid_starts_at_latest_first_message_and_waits_for_every_stream() -> None:
    a = GridAligner([StreamSpec("x", 1), StreamSpec("y", 1)], period_ns=10)
    a.push("x", 0, [0.0])
    a.push("x", 100, [10.0])
    assert a.ready() == []  # y has nothing yet
    a.push("y", 5, [1.0])
    a.push("y", 25, [3.0])
    rows = a.ready()
    assert [g for g, _ in rows] == [5, 15, 25]
    assert [float(r["x"][0]) for _, r in rows] == pytest.approx([0.5, 1.5, 2.5])
    assert [float(r["y"][0]) for _, r in rows] == pytest.approx([1.0, 2.0, 3.0])


def test_period_anchor_lands_on_multiples_of_the_period() -> None:
    a = GridAligner([StreamSpec("x", 1)], period_ns=10, anchor="period")
    a.push("x", 7, [0.0])
    a.push("x", 27, [2.0])
    assert [g for g, _ in a.ready()] == [10, 20]


def test_angles_interpolate_the_short_way_round_pi() -> None:
    a = GridAligner([StreamSpec("q", 1, "angle")], period_ns=10)
    a.push("q", 0, [np.pi - 0.1])
    a.push("q", 20, [-np.pi + 0.1])  # +0.2 rad across +-pi
    rows = a.ready()
    mid = float(rows[1][1]["q"][0])
    assert abs(abs(mid) - np.pi) < 1e-9  # at pi, not swinging through zero


def test_drops_are_counted_by_reason_and_never_reorder() -> None:
    a = GridAligner([StreamSpec("x", 1), StreamSpec("b", 1, wait=False)], period_ns=10)
    assert a.push("x", 0, [0.0]) is None
    assert a.push("b", 0, [5.0]) is None
    assert a.push("x", 0, [9.0]) == "duplicate"
    assert a.push("x", 30, [3.0]) is None
    assert a.push("x", 20, [2.0]) == "out_of_order"
    rows = a.ready()
    assert [g for g, _ in rows] == [0, 10, 20, 30]
    assert [float(r["b"][0]) for _, r in rows] == [5.0] * 4  # held, not waited for
    assert a.push("b", 25, [6.0]) is None  # after its grid point: held from the next one
    assert a.push("x", 40, [4.0]) is None
    assert [float(r["b"][0]) for _, r in a.ready()] == [6.0]
    assert a.push("b", 20, [7.0]) == "out_of_order"
    assert a.dropped["x"] == {"out_of_order": 1, "duplicate": 1, "late": 0}
    assert a.dropped_total() == {"out_of_order": 2, "duplicate": 1, "late": 0}


def test_wrong_width_is_a_clear_error() -> None:
    a = GridAligner([StreamSpec("x", 3)])
    with pytest.raises(ValueError, match="takes 3 values, got 2"):
        a.push("x", 0, [1.0, 2.0])


def test_gap_is_skipped_not_interpolated() -> None:
    a = GridAligner([StreamSpec("x", 1)], period_ns=10, max_gap_ns=25)
    a.push("x", 0, [0.0])
    a.push("x", 10, [1.0])
    a.push("x", 100, [10.0])  # a link cut between 10 and 100
    assert [g for g, _ in a.ready()] == [0, 10, 100]
    assert a.gap_frames == 8


def _old_import(t: np.ndarray, v: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """What import-ros2 computed before the aligner was shared (np.interp per column)."""
    order = np.argsort(t, kind="stable")
    return np.stack([np.interp(grid.astype(float), t[order].astype(float), v[order, j])
                     for j in range(v.shape[1])], axis=1)


@settings(max_examples=40, derandomize=True, deadline=None)
@given(seed=st.integers(0, 10_000), n_x=st.integers(2, 40), n_y=st.integers(2, 40))
def test_batch_matches_np_interp_and_streaming_matches_batch(seed: int, n_x: int,
                                                             n_y: int) -> None:
    rng = np.random.default_rng(seed)
    tx = np.sort(rng.choice(2000, n_x, replace=False)).astype(np.int64)
    ty = np.sort(rng.choice(2000, n_y, replace=False)).astype(np.int64)
    vx = rng.normal(size=(n_x, 2))
    vy = rng.uniform(-np.pi, np.pi, size=(n_y, 1))
    specs = [StreamSpec("x", 2), StreamSpec("y", 1, "angle")]
    grid, out, _ = align_arrays({"x": (tx, vx), "y": (ty, vy)}, specs, period_ns=37)
    t0, t1 = max(tx[0], ty[0]), min(tx[-1], ty[-1])
    expected_grid = np.arange(t0, t1 + 1, 37) if t1 >= t0 else np.array([], dtype=np.int64)
    np.testing.assert_array_equal(grid, expected_grid)
    if len(grid):
        np.testing.assert_allclose(out["x"], _old_import(tx, vx, grid), atol=1e-12)
        want_y = wrap_angle(_old_import(ty, np.unwrap(vy, axis=0), grid))
        np.testing.assert_allclose(np.cos(out["y"] - want_y), 1.0, atol=1e-12)
    # Live: the same messages interleaved in arrival order give the same frames.
    live = GridAligner(specs, period_ns=37)
    events = sorted([(int(t), "x", vx[i]) for i, t in enumerate(tx)]
                    + [(int(t), "y", vy[i]) for i, t in enumerate(ty)], key=lambda e: e[0])
    rows = []
    for t, name, v in events:
        live.push(name, t, v)
        rows.extend(live.ready())
    assert [g for g, _ in rows] == list(grid)
    if rows:
        np.testing.assert_allclose(np.stack([r["x"] for _, r in rows]), out["x"], atol=1e-12)


def _numpy_aligner_maths(t: NDArray[np.int64], v: NDArray[np.float64], grid: list[int], *,
                         angle: bool) -> NDArray[np.float64]:
    """The aligner's maths as it was done in numpy arrays (before it moved to Python floats
    for speed): the unwrap, the interpolation and the wrap, operation by operation."""
    def wrap(a: NDArray[np.float64]) -> NDArray[np.float64]:
        a = a + np.pi
        np.mod(a, 2 * np.pi, out=a)
        return a - np.pi

    u = v.copy()
    if angle:
        for i in range(1, len(v)):
            d = wrap(v[i] - v[i - 1])
            d += u[i - 1]
            u[i] = d
    out = []
    for g in grid:
        i = int(np.searchsorted(t, g, side="right")) - 1
        if t[i] == g:
            out.append(wrap(u[i]) if angle else u[i])
            continue
        o = u[i + 1] - u[i]
        o *= (g - int(t[i])) / (int(t[i + 1]) - int(t[i]))
        o += u[i]
        out.append(wrap(o) if angle else o)
    return np.array(out)


@settings(max_examples=60, derandomize=True, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(2, 60), scale=st.sampled_from([0.1, 3.0, 50.0]))
def test_aligner_maths_are_the_numpy_maths(seed: int, n: int, scale: float) -> None:
    """The unwrap of every message and the interpolation of the unwrapped values (as
    import-ros2 did in numpy), within rounding: the aligner takes only the step it uses the
    short way round, so it adds its rounding to the message's value, not to a sum of steps."""
    rng = np.random.default_rng(seed)
    t = np.sort(rng.choice(5000, n, replace=False)).astype(np.int64)
    v = rng.normal(scale=scale, size=(n, 6))
    for kind in ("linear", "angle"):
        a = GridAligner([StreamSpec("x", 6, kind)], period_ns=7)  # type: ignore[arg-type]
        rows = []
        for ti, vi in zip(t, v, strict=True):
            a.push("x", int(ti), vi)
            rows.extend(a.ready())
        grid = [g for g, _ in rows]
        assert grid == list(range(int(t[0]), int(t[-1]) + 1, 7))
        want = _numpy_aligner_maths(t, v, grid, angle=kind == "angle")
        got = np.array([r["x"] for _, r in rows])
        if kind == "linear":  # the same operations as numpy's: the same bits
            assert got.tobytes() == want.tobytes()
        else:  # compare on the circle: -pi and +pi are the same angle
            got, want = np.exp(1j * got), np.exp(1j * want)
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * max(scale, 1.0))


def test_a_nan_angle_spoils_only_the_frames_it_is_interpolated_into() -> None:
    """Angle steps are taken between the two messages either side of a grid point, so one
    NaN leg angle is not carried into every later frame (as an unwrap of each message was)."""
    a = GridAligner([StreamSpec("x", 1, "angle")], period_ns=10)
    rows = []
    for k, v in enumerate((0.1, float("nan"), 0.2, 0.3, 0.4)):
        a.push("x", 10 * k, [v])
        rows.extend(a.ready())
    got = [float(r["x"][0]) for _, r in rows]
    assert got[0] == pytest.approx(0.1) and np.isnan(got[1])
    np.testing.assert_allclose(got[2:], [0.2, 0.3, 0.4], atol=1e-12)
    # between messages too: grid points 5 ns apart, every other one interpolated
    a = GridAligner([StreamSpec("x", 1, "angle")], period_ns=5)
    rows = []
    for k, v in enumerate((0.1, float("nan"), 0.2, 0.3, 0.4)):
        a.push("x", 10 * k, [v])
        rows.extend(a.ready())
    got = {g: float(r["x"][0]) for g, r in rows}
    assert all(np.isnan(got[g]) for g in (5, 10, 15))
    np.testing.assert_allclose([got[g] for g in (20, 25, 30, 35, 40)],
                               [0.2, 0.25, 0.3, 0.35, 0.4], atol=1e-12)


@settings(max_examples=60, derandomize=True, deadline=None)
@given(seed=st.integers(0, 10_000), width=st.integers(1, 13), data=st.data())
def test_generated_kernels_are_bit_identical_to_the_loops(seed: int, width: int,
                                                          data: st.DataObject) -> None:
    """The straight-line interpolation code (``_kernels``) computes exactly what the loops
    of the comprehensions did, value by value, angles across +-pi and far beyond."""
    angles = data.draw(st.integers(0, width))
    rng = np.random.default_rng(seed)
    fast, ref = _kernels(angles, width), _loop_kernels(angles, width)
    for _ in range(20):
        v_a = tuple(rng.normal(scale=5.0, size=width).tolist())
        v_b = tuple(rng.normal(scale=5.0, size=width).tolist())
        f = float(rng.uniform())
        assert list(fast[0](v_a, v_b, f)) == list(ref[0](v_a, v_b, f))
        if angles:
            assert fast[1] is not None and ref[1] is not None
            assert list(fast[1](v_a)) == list(ref[1](v_a))
        else:
            assert fast[1] is None and ref[1] is None


def test_a_wide_stream_takes_the_loops_and_a_mixed_stream_wraps_only_its_angles() -> None:
    a = GridAligner([StreamSpec("w", 100, "angle", angle_values=50)], period_ns=10)
    a.push("w", 0, [3.0] * 100)
    a.push("w", 20, [-3.0] * 100)  # angles: 0.283 rad the short way round, across pi
    (g0, r0), (g1, r1), (g2, _) = a.ready()
    assert (g0, g1, g2) == (0, 10, 20)
    assert r0["w"] == pytest.approx([3.0] * 100)
    assert r1["w"][:50] == pytest.approx([-np.pi] * 50)  # half way: at +-pi
    assert r1["w"][50:] == pytest.approx([0.0] * 50)  # linear: half way to -3


@pytest.mark.parametrize("spec", [dict(width=0), dict(width=3, angle_values=2),
                                  dict(width=3, kind="angle", angle_values=4)])
def test_a_bad_stream_spec_is_a_clear_error(spec: dict[str, object]) -> None:
    with pytest.raises(ValueError, match="stream s:"):
        StreamSpec("s", **spec)  # type: ignore[arg-type]
