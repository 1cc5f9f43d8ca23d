"""Rigid motions of the plane, SE(2).

A :class:`Pose2` ``T_ab = (x, y, theta)`` maps points from frame ``b`` into frame ``a``:
``p_a = R(theta) p_b + t``.  Composition ``T_ac = T_ab @ T_bc``.  A :class:`Twist2D`
``(omega, vx, vy)`` is a body-frame velocity; :func:`integrate_twist` is the exact SE(2)
exponential map (Lynch & Park, *Modern Robotics*, section 3.3.3; Barfoot, *State Estimation for
Robotics*, section 7.1.3 restricted to the plane).

:func:`wrap_angle` is the one angle wrap used by every residual, gate and metric.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

#: Below this |omega| the exponential map uses its Taylor series (pure translation limit).
_SMALL_ANGLE = 1e-9


def wrap_angle(angle: float) -> float:
    """Wrap an angle in radians into the half-open interval (-pi, pi]."""
    wrapped = math.remainder(angle, 2.0 * math.pi)  # in [-pi, pi]
    return math.pi if wrapped == -math.pi else wrapped


def wrap_angles(angles: ArrayLike) -> FloatArray:
    """Vectorised :func:`wrap_angle`: every element into (-pi, pi]."""
    a = np.asarray(angles, dtype=np.float64)
    wrapped = np.remainder(a + np.pi, 2.0 * np.pi) - np.pi  # in [-pi, pi)
    return np.where(wrapped <= -np.pi, np.pi, wrapped)


def rotation_matrix(theta: float) -> FloatArray:
    """The 2x2 rotation matrix R(theta)."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


@dataclass(frozen=True, slots=True)
class Twist2D:
    """A planar body-frame twist: angular rate ``omega`` [rad/s] and linear ``vx``, ``vy`` [m/s].

    Used also as a finite increment (a twist integrated over unit time).
    """

    omega: float
    vx: float
    vy: float = 0.0

    def scaled(self, dt: float) -> Twist2D:
        """The twist times ``dt``: a velocity over ``dt`` seconds becomes an increment."""
        return Twist2D(self.omega * dt, self.vx * dt, self.vy * dt)

    def as_array(self) -> FloatArray:
        """``[omega, vx, vy]``."""
        return np.array([self.omega, self.vx, self.vy])


@dataclass(frozen=True, slots=True)
class Pose2:
    """An element of SE(2): translation ``(x, y)`` in metres and heading ``theta`` in radians.

    ``theta`` is kept wrapped into (-pi, pi].
    """

    x: float
    y: float
    theta: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "x", float(self.x))
        object.__setattr__(self, "y", float(self.y))
        object.__setattr__(self, "theta", wrap_angle(float(self.theta)))

    @staticmethod
    def identity() -> Pose2:
        return Pose2(0.0, 0.0, 0.0)

    @staticmethod
    def from_array(values: ArrayLike) -> Pose2:
        """Build from ``[x, y, theta]``."""
        x, y, theta = np.asarray(values, dtype=np.float64).reshape(3)
        return Pose2(float(x), float(y), float(theta))

    @staticmethod
    def from_matrix(matrix: ArrayLike) -> Pose2:
        """Build from a 3x3 homogeneous matrix."""
        m = np.asarray(matrix, dtype=np.float64)
        return Pose2(float(m[0, 2]), float(m[1, 2]), math.atan2(m[1, 0], m[0, 0]))

    def as_array(self) -> FloatArray:
        """``[x, y, theta]``."""
        return np.array([self.x, self.y, self.theta])

    def as_matrix(self) -> FloatArray:
        """The 3x3 homogeneous matrix ``[[R, t], [0, 1]]``."""
        c, s = math.cos(self.theta), math.sin(self.theta)
        return np.array([[c, -s, self.x], [s, c, self.y], [0.0, 0.0, 1.0]])

    @property
    def translation(self) -> FloatArray:
        return np.array([self.x, self.y])

    def rotation(self) -> FloatArray:
        return rotation_matrix(self.theta)

    def compose(self, other: Pose2) -> Pose2:
        """``self @ other``: ``T_ac = T_ab @ T_bc``."""
        c, s = math.cos(self.theta), math.sin(self.theta)
        return Pose2(
            self.x + c * other.x - s * other.y,
            self.y + s * other.x + c * other.y,
            self.theta + other.theta,
        )

    def __matmul__(self, other: Pose2) -> Pose2:
        return self.compose(other)

    def inverse(self) -> Pose2:
        """``T_ba = T_ab^-1``."""
        c, s = math.cos(self.theta), math.sin(self.theta)
        return Pose2(-c * self.x - s * self.y, s * self.x - c * self.y, -self.theta)

    def between(self, other: Pose2) -> Pose2:
        """The relative pose ``self^-1 @ other`` (``other`` expressed in ``self``'s frame)."""
        return self.inverse().compose(other)

    def apply(self, points: ArrayLike) -> FloatArray:
        """Transform point(s) ``(2,)`` or ``(n, 2)`` from the child frame into this frame."""
        p = np.asarray(points, dtype=np.float64)
        return p @ self.rotation().T + self.translation

    def apply_vector(self, vectors: ArrayLike) -> FloatArray:
        """Rotate free vector(s) ``(2,)`` or ``(n, 2)``: rotation only, no translation."""
        v = np.asarray(vectors, dtype=np.float64)
        return v @ self.rotation().T

    def adjoint(self) -> FloatArray:
        """The 3x3 adjoint in ``[omega, vx, vy]`` order: ``xi_a = Ad(T_ab) xi_b``."""
        c, s = math.cos(self.theta), math.sin(self.theta)
        return np.array([[1.0, 0.0, 0.0], [self.y, c, -s], [-self.x, s, c]])

    def apply_twist(self, twist: Twist2D) -> Twist2D:
        """Change the frame of a twist with the adjoint: ``xi_a = Ad(T_ab) xi_b``."""
        omega, vx, vy = self.adjoint() @ twist.as_array()
        return Twist2D(float(omega), float(vx), float(vy))

    def distance_to(self, other: Pose2) -> float:
        """Euclidean distance between the two translations in metres."""
        return math.hypot(other.x - self.x, other.y - self.y)


def integrate_twist(twist: Twist2D) -> Pose2:
    """The exact SE(2) exponential: the pose reached by following ``twist`` for unit time.

    With ``w = omega``, ``v = (vx, vy)``: ``t = V(w) v`` where
    ``V(w) = [[sin w / w, -(1 - cos w) / w], [(1 - cos w) / w, sin w / w]]``,
    and ``theta = w``.  For ``|w| -> 0`` the Taylor series of the coefficients is used, so pure
    translation is exact; pure rotation (``v = 0``) gives ``t = 0`` exactly.
    """
    w, vx, vy = twist.omega, twist.vx, twist.vy
    if abs(w) < _SMALL_ANGLE:
        a = 1.0 - w * w / 6.0  # sin w / w
        b = w / 2.0 - w**3 / 24.0  # (1 - cos w) / w
    else:
        a = math.sin(w) / w
        b = 2.0 * math.sin(0.5 * w) ** 2 / w  # (1 - cos w) / w without cancellation
    return Pose2(a * vx - b * vy, b * vx + a * vy, w)


def log_pose(pose: Pose2) -> Twist2D:
    """The SE(2) logarithm: the unit-time twist whose exponential is ``pose``."""
    w = pose.theta
    if abs(w) < _SMALL_ANGLE:
        a = 1.0 - w * w / 6.0
        b = w / 2.0 - w**3 / 24.0
    else:
        a = math.sin(w) / w
        b = 2.0 * math.sin(0.5 * w) ** 2 / w
    det = a * a + b * b
    vx = (a * pose.x + b * pose.y) / det
    vy = (-b * pose.x + a * pose.y) / det
    return Twist2D(w, vx, vy)


def yaw_to_quaternion(theta: float) -> tuple[float, float, float, float]:
    """The one place a planar heading becomes a quaternion ``(x, y, z, w)`` about +z
    (:func:`yaws_to_quaternions` for an array)."""
    half = 0.5 * theta
    return (0.0, 0.0, math.sin(half), math.cos(half))


def yaws_to_quaternions(theta: FloatArray) -> FloatArray:
    """:func:`yaw_to_quaternion` of every heading: ``(n, 4)`` rows ``(x, y, z, w)``."""
    half = 0.5 * np.asarray(theta, dtype=np.float64).reshape(-1)
    out = np.zeros((len(half), 4))
    out[:, 2], out[:, 3] = np.sin(half), np.cos(half)
    return out


def quaternion_to_yaw(x: float, y: float, z: float, w: float) -> float:
    """Heading about +z of a quaternion ``(x, y, z, w)`` (roll and pitch are ignored)."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
