"""The EKF's Gaussian ``N(mu, Sigma)`` over ``[x_r, m1_x, m1_y, ...]``, in growable buffers.

The robot block ``x_r`` comes first: the pose ``(x, y, theta)`` and, when the filter carries
them, the pose's companions (the odometry calibration, :mod:`twinslam.ekf.robot_block`);
``robot_dim`` is its length and :meth:`StateGaussian.offset` the one place that says where a
landmark's entries are.

Storage: the mean and the covariance live in preallocated buffers sized for ``capacity``
landmarks; when a landmark is appended to a full buffer the capacity grows geometrically (by
``growth_factor``), so adding a landmark copies nothing in the common case and the occasional
reallocation costs amortised O(n) per landmark.  The covariance is kept in the **lower
triangle** of its square buffer (entries ``(i, j)`` with ``i >= j``); the upper triangle is not
maintained and nothing reads it.  Every accessor below mirrors where it returns a full row,
column or block, so the filter never indexes the buffer itself.

Why a triangle: the covariance update of a range-bearing observation is a rank-2 downdate
``Sigma <- Sigma - W W^T`` (see :meth:`StateGaussian.downdate`), which on the lower triangle is
one in-place BLAS pass over half the matrix (:func:`twinslam.ekf._blas.downdate_lower`) with
symmetry holding by construction.  The prediction touches the robot rows only (O(n)).

:func:`check_pose_covariance` validates the 3x3 covariance of every prediction's odometry step.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence

import numpy as np
from numpy.lib.stride_tricks import as_strided

from twinslam.ekf._blas import downdate_lower
from twinslam.ekf.errors import EkfError, EkfInputError
from twinslam.frontend.checks import check_covariance
from twinslam.frontend.se2 import wrap_angle
from twinslam.frontend.types import FloatArray

log = logging.getLogger(__name__)


def check_pose_covariance(cov: FloatArray, what: str) -> FloatArray:
    """A finite symmetric positive semi-definite 3x3 matrix, or :class:`EkfInputError`
    (:func:`twinslam.frontend.checks.check_covariance`, whose 3x3 accepting case is decided in
    scalars because every prediction makes this check)."""
    return check_covariance(cov, 3, what, definite=False, error=EkfInputError)


class StateGaussian:
    """Mean ``mu`` (length ``n = d + 2 m``) and covariance ``Sigma`` (``n x n``, lower triangle)
    of the robot block (length ``d``: the pose first) and ``m`` point landmarks, with room for
    ``capacity`` landmarks.  ``robot`` and ``robot_cov`` are the robot block's initial mean and
    covariance (the pose alone: ``d = 3``)."""

    def __init__(
        self, robot: FloatArray, robot_cov: FloatArray, *, capacity: int, growth_factor: float
    ) -> None:
        self._growth = growth_factor
        self._cap = capacity
        self._r = r = len(robot)
        dim = r + 2 * capacity
        self._x: FloatArray = np.zeros(dim)
        self._p: FloatArray = np.zeros((dim, dim))
        self._m = 0
        self._x[:r] = robot
        self._p[:r, :r] = 0.5 * (robot_cov + robot_cov.T)

    # -- sizes ---------------------------------------------------------------------------------

    @property
    def landmarks(self) -> int:
        """Landmarks in the state, ``m``."""
        return self._m

    @property
    def robot_dim(self) -> int:
        """Entries of the robot block, ``d`` (3: the pose alone)."""
        return self._r

    @property
    def dim(self) -> int:
        """``n = d + 2 m``."""
        return self._r + 2 * self._m

    def offset(self, j: int) -> int:
        """The state entry of landmark ``j``'s x coordinate (``y``: the next one), ``d + 2 j``."""
        return self._r + 2 * j

    @property
    def capacity(self) -> int:
        """Landmarks the buffers hold before the next reallocation."""
        return self._cap

    # -- reading -------------------------------------------------------------------------------

    @property
    def mean(self) -> FloatArray:
        """The mean ``mu`` as a writable view (length ``n``): the filter updates it in place."""
        out: FloatArray = self._x[: self.dim]
        return out

    def variance(self, i: int) -> float:
        """``Sigma[i, i]``."""
        return float(self._p[i, i])

    def dense(self) -> FloatArray:
        """A full symmetric copy of ``Sigma``."""
        n = self.dim
        lower = np.tril(self._p[:n, :n])
        out: FloatArray = lower + np.tril(lower, -1).T
        return out

    def robot_block(self) -> FloatArray:
        """A symmetric copy of the 3x3 pose block ``Sigma_rr`` (the robot block's other
        entries, when carried, are not in it: :meth:`robot_full`)."""
        out: FloatArray = self._p[:3, :3].copy()
        out[0, 1], out[0, 2], out[1, 2] = out[1, 0], out[2, 0], out[2, 1]
        return out

    def robot_full(self) -> FloatArray:
        """A symmetric copy of the whole ``d x d`` robot block."""
        block = self._p[: self._r, : self._r]
        out: FloatArray = np.tril(block) + np.tril(block, -1).T
        return out

    def robot_cross(self) -> FloatArray:
        """The landmark-pose block ``Sigma_mr`` (``(2 m, 3)``): a view, for reading only."""
        out: FloatArray = self._p[self._r : self.dim, :3]
        return out

    def robot_rows(self) -> FloatArray:
        """The pose rows ``Sigma_r,:`` (``(3, n)``) of the full matrix, a copy."""
        n = self.dim
        out = np.empty((3, n))
        out[:, :3] = self.robot_block()
        out[:, 3:] = self._p[3:n, :3].T
        return out

    def landmark_blocks(self) -> FloatArray:
        """Symmetric copies of the ``(m, 2, 2)`` landmark diagonal blocks (O(m))."""
        item = self._p.itemsize
        dim = self._p.shape[0]
        view: FloatArray = as_strided(
            self._p[self._r :, self._r :],
            shape=(self._m, 2, 2),
            strides=(2 * (dim + 1) * item, dim * item, item),
            writeable=False,
        )
        out: FloatArray = view.copy()
        out[:, 0, 1] = out[:, 1, 0]
        return out

    def column(self, i: int) -> FloatArray:
        """The full column ``Sigma[:, i]`` (length ``n``)."""
        n = self.dim
        out = np.empty(n)
        out[: i + 1] = self._p[i, : i + 1]
        out[i + 1 :] = self._p[i + 1 : n, i]
        return out

    def columns(self, cols: Sequence[int]) -> FloatArray:
        """Full columns ``Sigma[:, cols]`` (``(n, c)``)."""
        n = self.dim
        p = self._p[:n, :n]
        c = np.asarray(cols, dtype=np.int64)
        rows = np.arange(n)[:, None]
        out: FloatArray = np.where(rows >= c[None, :], p[:, c], p[c, :].T)
        return out

    def landmark_columns(self, a: int, extra: Sequence[int] = ()) -> FloatArray:
        """The five full columns ``Sigma[:, (0, 1, 2, a, a + 1)]`` (``(n, 5)``) that a
        range-bearing Jacobian of the landmark at state entry ``a`` touches, then the columns
        ``extra`` of the robot block (the range scale's): the fast form of :meth:`columns` for
        the per-observation update."""
        p = self._p[: self.dim, : self.dim]
        pc = p[:, [0, 1, 2, a, a + 1, *extra]]
        pc[0, 1] = p[1, 0]
        pc[:2, 2] = p[2, :2]
        pc[:a, 3] = p[a, :a]
        pc[: a + 1, 4] = p[a + 1, : a + 1]
        for k, c in enumerate(extra, start=5):
            pc[:c, k] = p[c, :c]
        return pc

    def block(self, cols: Sequence[int]) -> FloatArray:
        """The symmetric sub-matrix ``Sigma[cols][:, cols]``."""
        c = np.asarray(cols)
        sub = self._p[np.ix_(c, c)]
        out: FloatArray = np.where(c[:, None] >= c[None, :], sub, sub.T)
        return out

    # -- changing ------------------------------------------------------------------------------

    def propagate_robot(self, f_x: FloatArray, q: FloatArray) -> None:
        """The prediction's covariance: ``Sigma_rr <- F_x Sigma_rr F_x^T + Q`` and
        ``Sigma_mr <- Sigma_mr F_x^T`` over the whole robot block (``F_x``, ``Q``: ``d x d``;
        the landmark block is untouched; O(n))."""
        n = self.dim
        r = self._r
        p_rr = f_x @ self.robot_full() @ f_x.T + q
        self._p[:r, :r] = 0.5 * (p_rr + p_rr.T)
        if n > r:
            p_mr = self._p[r:n, :r]
            p_mr[...] = p_mr @ f_x.T

    def inflate_robot(self, k: float) -> None:
        """``Sigma_rr <- k Sigma_rr`` (``k >= 1``) on the 3x3 pose block only, the cross terms
        (with the landmarks and with the rest of the robot block) unchanged: the same as
        process noise ``(k - 1) Sigma_rr`` added to the pose alone, so ``Sigma`` stays
        positive semi-definite (the sum of two such matrices).  The odometry calibration is
        not inflated: an unmodelled motion moves the robot, not its odometry's scale."""
        self._p[:3, :3] *= k

    def update_2d(self, pht: FloatArray, s: FloatArray, y: FloatArray, what: str) -> float:
        """The Kalman update of one 2-D measurement: ``mu <- mu + K y`` (heading wrapped) and
        ``Sigma <- Sigma - W W^T`` with ``W = Sigma H^T L^-T``, ``S = L L^T`` by the closed-form
        2x2 Cholesky (a LAPACK call costs more than the arithmetic), so ``K = W L^-1``;
        ``pht`` is ``Sigma H^T`` ``(n, 2)``.  Returns ``d2 = y^T S^-1 y``; ``S`` not positive
        definite raises :class:`EkfError` naming ``what``."""
        s00, s10, s11 = float(s[0, 0]), float(s[1, 0]), float(s[1, 1])
        if s00 <= 0.0:
            raise EkfError(f"{what} is not positive definite: {s.tolist()}")
        l00 = math.sqrt(s00)
        l10 = s10 / l00
        rest = s11 - l10 * l10
        if rest <= 0.0:
            raise EkfError(f"{what} is not positive definite: {s.tolist()}")
        l11 = math.sqrt(rest)
        inv_lt = np.array([[1.0 / l00, -l10 / (l00 * l11)], [0.0, 1.0 / l11]])  # L^-T
        w = pht @ inv_lt
        v0 = float(y[0]) / l00
        v1 = (float(y[1]) - l10 * v0) / l11  # v = L^-1 y
        x = self.mean
        x += w @ np.array([v0, v1])  # K y = W L^-1 y
        x[2] = wrap_angle(float(x[2]))
        self.downdate(w)
        return v0 * v0 + v1 * v1

    def downdate(self, w: FloatArray) -> None:
        """``Sigma <- Sigma - W W^T`` in place (``W`` is ``(n, k)``), lower triangle, by BLAS
        where the matrix is large enough (:func:`twinslam.ekf._blas.downdate_lower`)."""
        n = self.dim
        downdate_lower(self._p[:n, :n], w)

    def append_landmark(self, mean: FloatArray, cross: FloatArray, cov: FloatArray) -> None:
        """Augment the state with one landmark: ``mu_m = mean``, ``Sigma_m,: = cross``
        (``(2, n)``, the rows against the current state) and ``Sigma_mm = cov`` (2x2)."""
        n = self.dim
        self._reserve(self._m + 1)
        self._x[n : n + 2] = mean
        self._p[n : n + 2, :n] = cross
        self._p[n : n + 2, n : n + 2] = cov
        self._m += 1

    def remove_landmark(self, j: int) -> None:
        """Take landmark ``j`` (state entries ``offset(j)`` and the next) out of the mean and the
        covariance: the marginal of the rest, which for a Gaussian is the rest of its rows and
        columns.  The entries after it move up two places (O(n^2)); the lower triangle stays a
        lower triangle because the order of the kept entries is kept."""
        if not 0 <= j < self._m:
            raise IndexError(f"landmark {j} outside 0..{self._m - 1}")
        n = self.dim
        a = self.offset(j)
        keep = np.delete(np.arange(n), [a, a + 1])
        self._x[: n - 2] = self._x[keep]
        self._p[: n - 2, : n - 2] = self._p[np.ix_(keep, keep)]
        self._x[n - 2 : n] = 0.0
        self._p[n - 2 : n, :n] = 0.0
        self._p[:n, n - 2 : n] = 0.0
        self._m -= 1

    def snapshot(self) -> tuple[FloatArray, FloatArray]:
        """Copies of the mean and of the stored covariance (only its lower triangle is
        meaningful), for :meth:`restore`."""
        n = self.dim
        return self._x[:n].copy(), self._p[:n, :n].copy()

    def restore(self, mean: FloatArray, stored: FloatArray) -> None:
        """Set the mean and the stored covariance (lower triangle read) of the current size."""
        n = self.dim
        self._x[:n] = mean
        self._p[:n, :n] = stored

    def _reserve(self, landmarks: int) -> None:
        """Make room for ``landmarks`` landmarks, reallocating geometrically when full."""
        if landmarks <= self._cap:
            return
        cap = max(landmarks, math.ceil(self._cap * self._growth))
        n = self.dim
        dim = self._r + 2 * cap
        x = np.zeros(dim)
        p = np.zeros((dim, dim))
        x[:n] = self._x[:n]
        p[:n, :n] = self._p[:n, :n]
        self._x, self._p, self._cap = x, p, cap
        log.debug("covariance capacity grown to %d landmarks", cap)
