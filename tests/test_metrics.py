"""Episode metrics and statistics on synthetic signals with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.dimensions import FOOT_RADIUS
from solo_gym.metrics import (
    Estimate,
    constant_phases,
    contact_slip_speed,
    max_in_windows,
    mean_ci,
    normalised_rmse,
    oscillation_amplitude,
    paired_difference,
    percentile_summary,
    rmse,
    tracking_metrics,
)

DT = 0.02  # seconds, the env step


def test_rmse_of_offset_and_sine():
    t = np.arange(0, 10, 0.001)
    assert rmse(np.full(5, 1.1), np.full(5, 1.0)) == pytest.approx(0.1)
    # A sine over whole periods: RMSE = amplitude / sqrt(2).
    assert rmse(0.3 * np.sin(2 * np.pi * t), np.zeros_like(t)) == pytest.approx(0.3 / math.sqrt(2), rel=1e-4)
    with pytest.raises(ValueError, match="one shape"):
        rmse(np.zeros(3), np.zeros(4))


def test_oscillation_amplitude_reads_the_window_only():
    t = np.arange(0, 8, DT)
    ref = np.where(t < 4, 0.4, 0.8)
    measured = ref + np.where((t >= 4) & (t <= 6), 0.15, 0.5) * np.sin(2 * np.pi * 2.5 * t)
    assert oscillation_amplitude(t, measured, ref, 4.0, 6.0) == pytest.approx(0.15, rel=1e-3)
    with pytest.raises(ValueError, match="no samples"):
        oscillation_amplitude(t, measured, ref, 9.0, 10.0)


def test_normalised_rmse_divides_by_the_peak_of_the_measurement():
    measured = np.array([0.0, 1.0, -2.0, 1.0])
    reference = measured + 0.2
    assert normalised_rmse(measured, reference) == pytest.approx(0.2 / 2.0)
    assert normalised_rmse(np.zeros(3), np.ones(3)) == 0.0


def test_constant_phases_of_a_piecewise_command():
    t = np.arange(0, 10 + DT / 2, DT)
    command = np.zeros((t.size, 3))
    command[:, 0] = np.interp(t, [0, 1, 4, 6, 9, 10], [0, 0, 0.8, 0.8, 0, 0])
    windows = constant_phases(t, command)
    assert windows == [pytest.approx((0.0, 1.0)), pytest.approx((4.0, 6.0)), pytest.approx((9.0, 10.0))]
    # A plateau shorter than the minimum duration is not a phase.
    assert constant_phases(t, command, min_duration=1.5) == [pytest.approx((4.0, 6.0))]
    assert max_in_windows(t, np.ones_like(t), []) is None


def test_tracking_metrics_on_known_errors():
    t = np.arange(DT, 8 + DT / 2, DT)
    command = np.zeros((t.size, 3))
    command[:, 0] = np.clip((t - 1.0) * 0.4, 0.0, 0.8)  # ramp 1-3 s, hold from 3 s
    error = np.zeros_like(command)
    error[:, 0] = 0.1 * np.sin(2 * np.pi * 2.5 * t)  # 20 samples per period, peaks on samples
    error[:, 1] = 0.05
    velocity = command + error
    m = tracking_metrics(t, velocity, command, hold_window=(4.0, 6.0))
    assert m["rmse_vx"] == pytest.approx(0.1 / math.sqrt(2), rel=1e-3)
    assert m["rmse_vy"] == pytest.approx(0.05)
    assert m["rmse_wz"] == 0.0
    assert m["nrmse_vy"] == pytest.approx(1.0)  # measured vy is the error itself
    assert m["osc_vx_hold"] == pytest.approx(0.1, rel=1e-3)
    assert m["osc_vy_hold"] == pytest.approx(0.05)
    assert m["osc_vx_const"] == pytest.approx(0.1, rel=1e-3)
    no_hold = tracking_metrics(t, velocity, command)
    assert no_hold["osc_vx_hold"] is None
    after_end = tracking_metrics(t, velocity, command, hold_window=(9.0, 10.0))
    assert after_end["osc_vx_hold"] is None


def test_contact_slip_speed_is_zero_for_rolling_and_the_speed_for_sliding():
    r = FOOT_RADIUS
    omega = np.array([[0.0, 10.0, 0.0], [-4.0, 0.0, 0.0]])
    # Rolling without slipping: the centre moves at r·ω (forward for +ωy, +y for -ωx).
    rolling = np.array([[r * 10.0, 0.0, 0.0], [0.0, r * 4.0, 0.0]])
    np.testing.assert_allclose(contact_slip_speed(rolling, omega, r), 0.0, atol=1e-15)
    sliding = np.array([[0.3, 0.4, -1.0], [0.0, 0.0, 0.0]])
    speeds = contact_slip_speed(sliding, np.zeros((2, 3)), r)
    np.testing.assert_allclose(speeds, [0.5, 0.0])  # vertical velocity is not slip


def test_percentile_summary():
    out = percentile_summary(np.arange(1, 101, dtype=float), scale=1e3)
    assert out["median"] == pytest.approx(50.5e3)
    assert out["p95"] == pytest.approx(95.05e3)
    assert out["max"] == pytest.approx(100e3)
    assert percentile_summary(np.array([])) == {"median": None, "p95": None, "max": None}


def test_mean_ci_uses_the_student_t_interval():
    est = mean_ci([1.0, 2.0, 3.0])
    # sd = 1, n = 3, t_{0.975, 2} = 4.302653
    assert est.mean == pytest.approx(2.0)
    assert est.half_width == pytest.approx(4.302653 / math.sqrt(3), rel=1e-6)
    assert est.n == 3
    single = mean_ci([0.5, None, float("nan")])
    assert single.n == 1 and single.mean == 0.5 and math.isnan(single.half_width)
    assert mean_ci([]).n == 0
    assert mean_ci([]).format() == "–"
    assert single.format() == "0.5"
    assert Estimate(0.123456, 0.0123, 5).format(3) == "0.123 ± 0.012"


def test_paired_difference_removes_the_between_seed_spread():
    a = [0.10, 0.30, 0.50, 0.70]  # a large spread across seeds
    b = [x + 0.02 for x in a]  # always 0.02 more
    diff = paired_difference(a, b)
    assert diff.mean == pytest.approx(0.02)
    assert diff.half_width == pytest.approx(0.0, abs=1e-12)
    assert diff.excludes_zero
    noisy = paired_difference(a, [x + 0.02 + e for x, e in zip(a, [0.03, -0.03, 0.04, -0.04], strict=True)])
    assert not noisy.excludes_zero  # the same mean difference, drowned in noise
    # Pairs with a missing value are dropped.
    assert paired_difference([1.0, None, 3.0], [2.0, 5.0, None]).n == 1
    with pytest.raises(ValueError, match="equal lengths"):
        paired_difference([1.0], [1.0, 2.0])
