"""The simulated robot: commands -> wheel rates -> encoders and ground motion, at 200 Hz.

Per control (= encoder) period ``k`` of ``T_e`` seconds, with physics step ``dt``:

1. the command source gives a twist for the true pose; inverse kinematics
   (:meth:`DiffDrive.wheels_from_twist`) gives wheel rates ``w_l, w_r``, scaled down together
   to ``DriveConfig.max_wheel_rate_rad_s`` and optionally passed through the TurtleBot3
   motor-command conventions;
2. every non-zero rate gets ``+ N(0, wheel_rate_std^2)``, held over the period (real motion:
   the encoders see it);
3. each physics step the wheels turn ``dphi = w dt`` (the encoders count this) while the floor
   sees ``dphi (1 + e_k)``, ``e_k ~ N(0, slip_fraction_std^2)`` drawn per wheel per period
   (the :class:`~twinslam.frontend.noise.WheelNoise` model); the pose follows the exact arc of
   forward kinematics on the floor increments (:func:`integrate_twist`);
4. a pose whose disc overlaps a cylinder or a wall is pushed out keeping its heading (the
   wheels keep turning and the encoders keep counting, as on a robot pushing against a wall);
5. the unmodelled events of the scenario (:mod:`twinslam.sim.events`): on a slip patch the
   floor increments are scaled by the patch's factors (the encoders still count ``dphi``); a
   displacement moves the pose at its time; both, and every collision, are logged;
6. at the end of the period the encoders report the cumulative wheel angles, floored to whole
   ticks when quantisation is on.

Because the wheel rates are held over each encoder period, the floor increments of the
sub-steps compose exactly to one arc, so with all noise off the wheel odometry reproduces the
true path to rounding error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twinslam.frontend.diffdrive import motor_command, motor_rate
from twinslam.frontend.se2 import integrate_twist
from twinslam.frontend.types import FloatArray
from twinslam.sim.commands import make_source
from twinslam.sim.events import EventLog, SimEvent
from twinslam.sim.scenario import Scenario
from twinslam.sim.world import WorldGeometry


@dataclass(frozen=True, slots=True)
class Motion:
    """The simulated motion at every physics step ``i`` (time ``i * step_ns``).

    ``x``, ``y`` [m] and ``theta`` [rad, unwrapped, continuous] of ``T_map_base``; cumulative
    encoder readings ``left_rad``, ``right_rad`` at every encoder step (``encoder_stride``
    physics steps apart, the first at time 0); ``collisions``: number of physics steps on which
    the robot was pushed out of an obstacle; ``events``: the unmodelled events in time order
    (slip on a patch, bumps, kidnaps, collisions; :class:`~twinslam.sim.events.SimEvent`).
    """

    step_ns: int
    x: FloatArray
    y: FloatArray
    theta: FloatArray
    encoder_stride: int
    left_rad: FloatArray
    right_rad: FloatArray
    collisions: int
    events: tuple[SimEvent, ...] = ()

    def pose_at(self, t_ns: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Poses at arbitrary times by linear interpolation between physics steps."""
        grid = np.arange(len(self.x), dtype=np.float64) * self.step_ns
        tq = np.asarray(t_ns, dtype=np.float64)
        return (np.interp(tq, grid, self.x), np.interp(tq, grid, self.y),
                np.interp(tq, grid, self.theta))


def simulate_motion(scenario: Scenario, rng: np.random.Generator) -> Motion:
    """Run the physics described in this module's docstring for the whole scenario.

    ``rng`` draws, in this order, the wheel-rate noise ``(periods, 2)`` and the slip fractions
    ``(periods, 2)``.
    """
    rates = scenario.rates
    step_ns = rates.physics_step_ns
    dt = step_ns * 1e-9
    stride = rates.steps_per(rates.encoder_hz, "rates.encoder_hz")
    periods = max(1, round(scenario.duration_s * rates.encoder_hz))
    noise = scenario.noise
    rate_noise = rng.standard_normal((periods, 2)) * noise.wheel_rate_std_rad_s
    slip = rng.standard_normal((periods, 2)) * noise.slip.slip_fraction_std

    robot = scenario.robot
    drive = robot.drive()
    r_w, track = robot.wheel_radius_m, robot.track_width_m
    radius = robot.collision_radius_m
    max_rate = scenario.drive.max_wheel_rate_rad_s
    use_motor = scenario.drive.motor_commands
    geometry = WorldGeometry(scenario.world)
    source = make_source(scenario.command, geometry)

    n = periods * stride
    xs = np.empty(n + 1)
    ys = np.empty(n + 1)
    ths = np.empty(n + 1)
    enc_l = np.empty(periods + 1)
    enc_r = np.empty(periods + 1)
    x, y, th = scenario.start.x, scenario.start.y, scenario.start.theta
    xs[0], ys[0], ths[0] = x, y, th
    cum_l = cum_r = 0.0
    enc_l[0] = enc_r[0] = 0.0
    collisions = 0
    log = EventLog(scenario.events, step_ns)
    i = 0
    for k in range(periods):
        twist = source.twist(k * stride * dt, x, y, th)
        wheels = drive.wheels_from_twist(twist)
        wl, wr = wheels.left, wheels.right
        peak = max(abs(wl), abs(wr))
        if peak > max_rate:
            wl, wr = wl * max_rate / peak, wr * max_rate / peak
        if use_motor:
            wl, wr = motor_rate(motor_command(wl)), motor_rate(motor_command(wr))
        if wl != 0.0:
            wl += rate_noise[k, 0]
        if wr != 0.0:
            wr += rate_noise[k, 1]
        dl, dr = wl * dt, wr * dt  # encoder-seen increments per physics step
        gl, gr = dl * (1.0 + slip[k, 0]), dr * (1.0 + slip[k, 1])  # floor increments
        fl, fr = log.floor_factors(x, y)
        log.state(i, "slip", (fl, fr) != (1.0, 1.0))
        gl, gr = gl * fl, gr * fr
        inc = integrate_twist(drive.twist_from_wheels(gl, gr))
        ix, iy, ith = inc.x, inc.y, r_w * (gr - gl) / track
        for _ in range(stride):
            c, s = math.cos(th), math.sin(th)
            nx, ny = x + c * ix - s * iy, y + s * ix + c * iy
            th += ith
            for dx, dy, dth, kind in log.displacements_at(i):
                nx, ny, th = nx + dx, ny + dy, th + dth
                log.instant(i, kind, dx, dy, dth)
            nx, ny, hit = geometry.resolve(nx, ny, radius)
            log.state(i, "collision", hit)
            if hit:
                collisions += 1
                if not geometry.is_free(nx, ny, radius):
                    nx, ny = x, y  # wedged: stay where the disc was free
            x, y = nx, ny
            i += 1
            xs[i], ys[i], ths[i] = x, y, th
        cum_l += dl * stride
        cum_r += dr * stride
        enc_l[k + 1], enc_r[k + 1] = cum_l, cum_r
    if noise.encoder_quantisation:
        tick = 2.0 * math.pi / robot.ticks_per_rev
        enc_l = np.floor(enc_l / tick) * tick
        enc_r = np.floor(enc_r / tick) * tick
    return Motion(step_ns, xs, ys, ths, stride, enc_l, enc_r, collisions, log.close(i))
