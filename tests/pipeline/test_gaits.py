"""The gait catalogue and the Buehler clock: hand-computed angles, validation, continuity."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.gaits import (
    CATALOGUE,
    LEG_NAMES,
    SPEED_FC_HZ,
    TRIPOD_A,
    TRIPOD_B,
    Gait,
    LegClock,
    buehler_angle,
    get_gait,
    wrap_angle,
)

RHEX = dict(duty_factor=0.6226, sweep_rad=0.6981, offset_rad=-0.15)


def _walk(fc: float = 1.0, pattern: str = "buehler_tripod", **kw: float) -> Gait:
    params = {**RHEX, **kw}
    return Gait(name="t", mode="walk", pattern=pattern, fc_hz=fc, **params)  # type: ignore[arg-type]


def test_buehler_stance_and_swing_by_hand() -> None:
    g = _walk(fc=1.0, duty_factor=0.5, sweep_rad=1.0, offset_rad=0.0)
    # Stance: from -0.5 rad to +0.5 rad over 0.5 s (2 rad/s); swing: 2*pi - 1 rad over 0.5 s.
    t = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
    a = buehler_angle(t, g, 0)
    swing_rate = (2 * math.pi - 1.0) / 0.5
    expected = [-0.5, 0.0, 0.5, 0.5 + 0.25 * swing_rate, -0.5 + 2 * math.pi]
    np.testing.assert_allclose(a, expected, atol=1e-12)


def test_buehler_rates_match_the_clock_definition() -> None:
    g = get_gait("speed_0.4")
    tc = 1 / g.fc_hz
    ts = g.duty_factor * tc
    t = np.linspace(0, tc, 2001)
    a = buehler_angle(t, g, "left_front")
    rate = np.diff(a) / np.diff(t)
    stance = t[:-1] < ts - 1e-3
    swing = (t[:-1] > ts + 1e-3) & (t[:-1] < tc - 1e-3)
    np.testing.assert_allclose(rate[stance], g.sweep_rad / ts, rtol=1e-6)
    np.testing.assert_allclose(rate[swing], (2 * math.pi - g.sweep_rad) / (tc - ts), rtol=1e-6)


def test_stance_is_centred_on_the_offset() -> None:
    g = get_gait("A")
    ts = g.duty_factor / g.fc_hz
    mid = buehler_angle([ts / 2], g, 0)[0]
    assert mid == pytest.approx(g.offset_rad)


def test_tripods_are_half_a_cycle_apart() -> None:
    g = get_gait("B")
    t = np.linspace(0, 3, 301)
    for a_leg in TRIPOD_A:
        np.testing.assert_allclose(buehler_angle(t, g, a_leg), buehler_angle(t, g, TRIPOD_A[0]))
    for b_leg in TRIPOD_B:
        shifted = buehler_angle(t + 0.5 / g.fc_hz, g, TRIPOD_A[0]) - 2 * math.pi
        np.testing.assert_allclose(buehler_angle(t, g, b_leg), shifted, atol=1e-9)


def test_wheel_mode_turns_at_constant_speed() -> None:
    g = get_gait("wheel_0.4")
    t = np.linspace(0, 2, 401)
    rate = np.diff(buehler_angle(t, g, 0)) / np.diff(t)
    np.testing.assert_allclose(rate, 2 * math.pi * g.fc_hz, rtol=1e-9)


def test_swim_is_a_cosine_with_the_middle_legs_off() -> None:
    g = get_gait("swim")
    t = np.array([0.0, 0.25 / g.fc_hz, 0.5 / g.fc_hz])
    a = buehler_angle(t, g, "left_front")
    np.testing.assert_allclose(a, [g.swim_amplitude_rad, 0.0, -g.swim_amplitude_rad], atol=1e-12)
    for middle in ("left_middle", "right_middle"):
        assert np.all(buehler_angle(t, g, middle) == g.swim_offset_rad)


def test_catalogue_holds_the_thesis_gaits() -> None:
    assert [get_gait(f"speed_{s}").fc_hz for s in (0.1, 0.2, 0.4, 0.6, 0.8)] == list(SPEED_FC_HZ)
    assert {n: get_gait(n).fc_hz for n in "ABCD"} == {
        "A": 1.5175, "B": 1.703, "C": 1.8765, "D": 2.05}
    assert any(g.pattern == "wheel_tripod" for g in CATALOGUE.values())
    assert any(g.mode == "swim" for g in CATALOGUE.values())


@pytest.mark.parametrize(
    ("field", "value", "words"),
    [
        ("fc_hz", 0.4, "0.5..3.0"),
        ("fc_hz", 3.5, "0.5..3.0"),
        ("fc_hz", float("nan"), "finite"),
        ("duty_factor", 1.0, "(0, 1)"),
        ("duty_factor", 0.0, "(0, 1)"),
        ("sweep_rad", float("nan"), "finite"),
        ("offset_rad", float("inf"), "finite"),
    ],
)
def test_bad_parameters_name_the_field(field: str, value: float, words: str) -> None:
    params = {**RHEX, "fc_hz": 1.0, field: value}
    with pytest.raises(ValueError, match=field) as err:
        Gait(name="bad", mode="walk", pattern="buehler_tripod", **params)  # type: ignore[arg-type]
    assert words in str(err.value)


def test_unknown_names_list_the_valid_ones() -> None:
    with pytest.raises(ValueError, match="valid gaits: .*'A'"):
        get_gait("Z")
    with pytest.raises(ValueError, match="valid legs"):
        buehler_angle([0.0], get_gait("A"), "tail")
    with pytest.raises(ValueError, match="mode must be one of"):
        Gait(name="x", mode="fly", pattern="buehler_tripod", fc_hz=1.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="pattern"):
        Gait(name="x", mode="walk", pattern="swim", fc_hz=1.0)


def test_gait_is_frozen() -> None:
    with pytest.raises(AttributeError):
        get_gait("A").fc_hz = 2.0  # type: ignore[misc]


def test_vectorised_over_time() -> None:
    g = get_gait("C")
    t = np.linspace(0, 5, 1000)
    loop = np.array([buehler_angle([x], g, 3)[0] for x in t])
    np.testing.assert_allclose(buehler_angle(t, g, 3), loop)


GAIT_NAMES = sorted(CATALOGUE)


@settings(max_examples=200, deadline=None)
@given(
    first=st.sampled_from(GAIT_NAMES),
    second=st.sampled_from(GAIT_NAMES),
    t_switch=st.floats(0.01, 5.0),
)
def test_gait_changes_never_make_a_leg_jump(first: str, second: str, t_switch: float) -> None:
    clock = LegClock(get_gait(first))
    before = clock.angles([t_switch])[0]
    clock.switch(get_gait(second), t_switch)
    after = clock.angles([t_switch])[0]
    np.testing.assert_allclose(wrap_angle(after - before), 0.0, atol=1e-9)
    # Beyond the switch instant the angle moves at a bounded rate (no hidden step).
    dt = 1e-4
    t = t_switch + np.arange(0, 0.5, dt)
    a = clock.angles(t)
    max_rate = 2 * math.pi * 3.0 / (1 - 0.99) + 100.0
    assert np.all(np.abs(np.diff(a, axis=0)) / dt < max_rate)


def test_same_pattern_switch_keeps_the_phase_exactly() -> None:
    clock = LegClock(get_gait("speed_0.1"))
    clock.switch(get_gait("D"), 1.0)
    a = clock.angles([1.0, 1.1])
    # After the switch the clock advances at D's fc from the same phase: no blend needed.
    p = 1.146 * 1.0 + 2.05 * 0.1
    expected = [buehler_angle([p / 2.05], get_gait("D"), leg)[0] for leg in range(6)]
    np.testing.assert_allclose(a[1], expected, atol=1e-9)


def test_leg_names_follow_facts() -> None:
    assert LEG_NAMES[0] == "left_front" and LEG_NAMES[-1] == "right_rear"


def test_starting_to_swim_after_many_strides_takes_the_short_way_round() -> None:
    clock = LegClock(get_gait("D"))
    t = 30.0  # ~60 strides: the unwrapped walking angle is hundreds of radians
    clock.switch(get_gait("swim"), t)
    a = clock.angles(t + np.linspace(0, 0.25, 50))
    # The blend covers at most half a turn; the flippers never spin back through the strides.
    assert np.all(np.abs(a) <= math.pi + get_gait("swim").swim_amplitude_rad + 1e-9)
