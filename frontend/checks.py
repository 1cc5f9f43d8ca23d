"""The project's value checks, each written once.

Every configuration dataclass and every back end validates numbers and covariances through these
functions, so that one rule (what "positive", "finite" or "a covariance" means) holds everywhere
and each error names the owner, the field and the value.  ``error`` chooses the exception class
(a back end raises its own input error, a configuration a :class:`ConfigError`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from twinslam.frontend.errors import ConfigError, TwinslamError

FloatArray = NDArray[np.float64]

#: Relative tolerance on the asymmetry of a covariance (against its largest entry).
SYMMETRY_RTOL = 1e-9


def _field(owner: str, name: str) -> str:
    return f"{owner}.{name}" if owner else name


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)


def require_positive(
    owner: str, *, allow_inf: bool = False, error: type[TwinslamError] = ConfigError,
    **values: Any,
) -> None:
    """Each of ``values`` is a number ``> 0`` and finite (``inf`` allowed with ``allow_inf``)."""
    for name, value in values.items():
        ok = _is_number(value) and value > 0 and (allow_inf or math.isfinite(value))
        if not ok or math.isnan(value):
            what = "a positive number" + (" (or .inf)" if allow_inf else "")
            raise error(f"{_field(owner, name)} must be {what}, got {value!r}")


def require_nonnegative(
    owner: str, *, allow_inf: bool = False, error: type[TwinslamError] = ConfigError,
    **values: Any,
) -> None:
    """Each of ``values`` is a number ``>= 0`` and finite (``inf`` allowed with ``allow_inf``)."""
    for name, value in values.items():
        ok = _is_number(value) and value >= 0 and (allow_inf or math.isfinite(value))
        if not ok or math.isnan(value):
            what = "a number >= 0" + (" (or .inf)" if allow_inf else "")
            raise error(f"{_field(owner, name)} must be {what}, got {value!r}")


def require_finite(owner: str, *, error: type[TwinslamError] = ConfigError, **values: Any) -> None:
    """Each of ``values`` is a finite number."""
    for name, value in values.items():
        if not (_is_number(value) and math.isfinite(value)):
            raise error(f"{_field(owner, name)} must be a finite number, got {value!r}")


def require_fraction(
    owner: str, *, open_low: bool = True, error: type[TwinslamError] = ConfigError,
    **values: Any,
) -> None:
    """Each of ``values`` lies in ``(0, 1]`` (``[0, 1]`` with ``open_low=False``)."""
    for name, value in values.items():
        ok = _is_number(value) and math.isfinite(value) and value <= 1
        ok = ok and (value > 0 if open_low else value >= 0)
        if not ok:
            interval = "(0, 1]" if open_low else "[0, 1]"
            raise error(f"{_field(owner, name)} must be in {interval}, got {value!r}")


def _accepts_psd_3x3(c: FloatArray) -> bool:
    """The accepting case of :func:`check_covariance` for a 3x3 positive semi-definite matrix,
    decided in scalars.

    Every odometry step of every back end carries a 3x3 covariance, so this runs thousands of
    times a run: finite, symmetric within ``SYMMETRY_RTOL``, and a 3x3 LDL^T of the symmetric
    part shifted by ``1e-12`` of its scale succeeds, about ten times cheaper than the numpy
    calls.  ``False`` only means "not decided here": the general checks then accept the matrix
    or raise with the reason."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = c.tolist()
    values = (a00, a01, a02, a10, a11, a12, a20, a21, a22)
    if not all(math.isfinite(v) for v in values):
        return False
    scale = max(max(abs(v) for v in values), 1e-300)
    tol = SYMMETRY_RTOL * scale
    if abs(a01 - a10) > tol or abs(a02 - a20) > tol or abs(a12 - a21) > tol:
        return False
    s01, s02, s12 = 0.5 * (a01 + a10), 0.5 * (a02 + a20), 0.5 * (a12 + a21)
    shift = 1e-12 * scale
    d0 = a00 + shift
    if d0 <= 0.0:
        return False
    l10, l20 = s01 / d0, s02 / d0
    d1 = a11 + shift - l10 * s01
    if d1 <= 0.0:
        return False
    r12 = s12 - l20 * s01
    return bool(a22 + shift - l20 * s02 - r12 * r12 / d1 > 0.0)


def check_covariance(
    cov: Any, n: int, what: str, *, definite: bool = True,
    error: type[TwinslamError] = ConfigError,
) -> FloatArray:
    """An ``n x n`` covariance: finite, symmetric, positive definite (semi-definite with
    ``definite=False``).  Returns the float64 array; raises ``error`` naming ``what``."""
    c = np.asarray(cov, dtype=np.float64)
    if n == 3 and not definite and c.shape == (3, 3) and _accepts_psd_3x3(c):
        return c
    if c.shape != (n, n):
        raise error(f"{what}: covariance must be {n}x{n}, got shape {c.shape}")
    if not np.all(np.isfinite(c)):
        raise error(f"{what}: covariance has non-finite entries: {c.tolist()}")
    scale = max(float(np.abs(c).max()), 1e-300)
    if float(np.abs(c - c.T).max()) > SYMMETRY_RTOL * scale:
        raise error(f"{what}: covariance is not symmetric: {c.tolist()}")
    if definite:
        try:
            np.linalg.cholesky(c)
        except np.linalg.LinAlgError:
            raise error(f"{what}: covariance is not positive definite: {c.tolist()}") from None
    else:
        w = np.linalg.eigvalsh(c)
        if w.min() < -1e-12 * scale:
            raise error(
                f"{what}: covariance is not positive semi-definite "
                f"(smallest eigenvalue {w.min():.3e}): {c.tolist()}"
            )
    return c


def check_covariances_2x2(
    covs: Any, what: str, *, error: type[TwinslamError] = ConfigError
) -> None:
    """Vectorised check of ``(k, 2, 2)`` covariances: finite, symmetric, positive definite."""
    c = np.asarray(covs, dtype=np.float64)
    if c.ndim != 3 or c.shape[1:] != (2, 2):
        raise error(f"{what}: expected covariances of shape (k, 2, 2), got {c.shape}")
    if len(c) == 0:
        return
    finite = np.all(np.isfinite(c), axis=(1, 2))
    with np.errstate(invalid="ignore"):
        scale = np.maximum(np.abs(c).max(axis=(1, 2)), 1e-300)
        symmetric = np.abs(c[:, 0, 1] - c[:, 1, 0]) <= SYMMETRY_RTOL * scale
        det = c[:, 0, 0] * c[:, 1, 1] - c[:, 0, 1] * c[:, 1, 0]
        ok = finite & symmetric & (c[:, 0, 0] > 0) & (det > 0)
    if not ok.all():
        i = int(np.flatnonzero(~ok)[0])
        problem = (
            "is not finite" if not finite[i]
            else "is not symmetric" if not symmetric[i]
            else "is not positive definite"
        )
        raise error(f"{what}, observation {i}: covariance {problem}: {c[i].tolist()}")


def require_choice(
    owner: str,
    name: str,
    value: Any,
    choices: tuple[Any, ...],
    *,
    error: type[TwinslamError] = ConfigError,
) -> None:
    """``value`` is one of ``choices`` (an option whose type is a ``Literal``)."""
    if value not in choices:
        allowed = ", ".join(repr(c) for c in choices)
        raise error(f"{_field(owner, name)} must be one of {allowed}, got {value!r}")
