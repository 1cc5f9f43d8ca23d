"""The one confidence ellipse (twinslam.compare.geometry) and the wrapped heading-error plot
(twinslam.compare.report_figures)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twinslam.compare.geometry import CHI2_95_2DOF, chi2_2dof, ellipse_points
from twinslam.compare.report import evaluate
from twinslam.compare.report_figures import errors_figure, wrapped_for_plot
from twinslam.compare.runner import EstimatorRun, RunResult
from twinslam.frontend.se2 import Pose2
from twinslam.frontend.types import NS_PER_S, TrajectoryPoint, TruthSample


def test_chi_square_2dof_95_is_minus_two_log_five_percent() -> None:
    assert pytest.approx(-2.0 * math.log(0.05), rel=1e-15) == CHI2_95_2DOF
    assert pytest.approx(5.991464547107979, rel=1e-15) == CHI2_95_2DOF
    assert chi2_2dof(0.5) == pytest.approx(2.0 * math.log(2.0), rel=1e-15)
    with pytest.raises(ValueError, match="confidence"):
        chi2_2dof(1.0)


def test_ellipse_of_a_diagonal_covariance_has_semi_axes_sqrt_5991_sigma() -> None:
    # sigma_x = 2, sigma_y = 1: semi-axes 2 sqrt(5.991) along x and sqrt(5.991) along y
    ring = ellipse_points(np.array([1.0, -1.0]), np.diag([4.0, 1.0]), 48)
    assert ring.shape == (49, 2)
    d = ring - [1.0, -1.0]
    k = math.sqrt(5.991464547107979)
    assert np.abs(d[:, 0]).max() == pytest.approx(2.0 * k, rel=1e-12)
    assert np.abs(d[:, 1]).max() == pytest.approx(k, rel=1e-12)
    np.testing.assert_allclose((d[:, 0] / 2.0) ** 2 + d[:, 1] ** 2, k**2, rtol=1e-12)


def test_ellipse_is_the_95_percent_contour_and_refuses_bad_covariances() -> None:
    mu = np.array([1.0, -2.0])
    cov = np.array([[0.09, 0.03], [0.03, 0.04]])
    ring = ellipse_points(mu, cov)
    d = ring - mu
    d2 = np.einsum("ni,ij,nj->n", d, np.linalg.inv(cov), d)
    np.testing.assert_allclose(d2, CHI2_95_2DOF, rtol=1e-12)
    np.testing.assert_allclose(ring[0], ring[-1], atol=1e-15)
    with pytest.raises(ValueError, match="positive semi-definite"):
        ellipse_points(mu, np.array([[1.0, 0.0], [0.0, -1.0]]))
    with pytest.raises(ValueError, match="not finite"):
        ellipse_points(mu, np.array([[np.nan, 0.0], [0.0, 1.0]]))


def test_wrapped_for_plot_breaks_the_line_where_the_angle_wraps() -> None:
    t = np.linspace(0.0, 10.0, 101)
    x, y = wrapped_for_plot(t, 1.0 * t)  # 10 rad: wraps at pi, 3 pi
    assert len(x) == len(y) == 103
    assert np.count_nonzero(np.isnan(y)) == 2
    finite = y[np.isfinite(y)]
    assert finite.min() > -math.pi
    assert finite.max() <= math.pi
    np.testing.assert_array_equal(np.isnan(x), np.isnan(y))


def _spinning_odometry() -> RunResult:
    """A robot standing still at heading 0 whose odometry turns at 0.5 rad/s for 40 s: a
    heading error growing to 20 rad, which wraps at pi, 3 pi and 5 pi."""
    truth = tuple(TruthSample(k * NS_PER_S // 10, Pose2.identity()) for k in range(401))
    points = tuple(
        TrajectoryPoint(s.stamp_ns, Pose2(0.0, 0.0, 0.05 * k), np.eye(3) * (1e-2 * (1 + k)))
        for k, s in enumerate(truth)
    )
    odometry = EstimatorRun("odometry", points, None, (), (), 0.0, 0.0)
    return RunResult(
        recording_name="spin",
        truth=truth,
        odom_poses=(),
        true_landmarks=None,
        estimators={"odometry": odometry},
        frontend_s=0.0,
        total_s=0.0,
        steps=400,
        updates=0,
        observations=0,
        sensor="fake",
        shared_association=False,
        interrupted=False,
        notes=(),
        metadata={},
    )


def test_the_plotted_heading_error_stays_within_minus_pi_pi() -> None:
    import matplotlib.pyplot as plt

    fig = errors_figure(evaluate(_spinning_odometry()))
    assert fig is not None
    heading_ax = fig.axes[2]
    assert heading_ax.get_ylabel() == "heading error [rad]"
    (line,) = heading_ax.get_lines()
    y = np.asarray(line.get_ydata(), dtype=np.float64)
    finite = y[np.isfinite(y)]
    assert len(finite) == 401
    assert finite.min() > -math.pi
    assert finite.max() <= math.pi
    # no drawn segment jumps across the axis: the line is broken at each of the three wraps
    runs = np.split(y, np.flatnonzero(np.isnan(y)))
    assert len(runs) == 4
    for run in runs:
        seg = run[np.isfinite(run)]
        assert np.all(np.abs(np.diff(seg)) <= math.pi)
    # the band (3 sigma, up to 6 rad here) is clipped to the possible range of a heading error
    low, high = heading_ax.get_ylim()
    assert low > -1.2 * math.pi
    assert high < 1.2 * math.pi
    plt.close(fig)
