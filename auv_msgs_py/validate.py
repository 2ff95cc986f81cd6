"""
Input validation at every subscription (ROS-free): what a stage lets into its core.

Every message a stage receives goes through :meth:`InputGuard.check` first (the stages'
``on_*`` methods call it, so the nodes, the headless runner and the tests take the same
path). A message is rejected, counted and never reaches the core when

* a value it carries is NaN or infinite (``nonfinite``);
* a value is outside its physical range (``range``; the limits are the constants below:
  generous bounds of what any vehicle of this package can do, not tuning);
* its ``header.frame_id`` (or the odometry ``child_frame_id``) is not the one of its topic
  in :mod:`auv_msgs_py.topics` (``frame``);
* its stamp is malformed or earlier than the last accepted stamp of the same topic
  (``backwards``; an equal stamp is passed on: the stages ignore duplicates);
* its stamp is more than ``max_future_ns`` after the stage's clock (``future``; only once
  the clock is known, i.e. :meth:`~auv_msgs_py.stage.Stage.on_time` was called);
* its structure is incomplete (a reference without a point, actuators without their
  joints: ``structure``).

The checks are plain float comparisons on the message fields (a few microseconds per
message, no numpy). A comparison ``lo <= x <= hi`` is false for NaN and for +-inf
beyond the bounds, so one comparison per field does both checks; the kind is told apart
only on failure.
"""

from __future__ import annotations

import math
from typing import Any, Callable, Dict, Optional, Tuple

from .topics import ACTUATOR_NAMES, REFERENCE_JOINT, topic

_NS = 1_000_000_000
_isfinite = math.isfinite

# --- physical ranges (inclusive) -------------------------------------------------------------
#: Depth of a vehicle or reference, positive down (m): 1 km above the surface (a model
#: that flies off is caught before its numbers overflow) to 20 km (deeper than any ocean).
DEPTH_RANGE_M = (-1000.0, 20000.0)
#: North/east position bound (m).
MAX_POSITION_M = 1e7
#: Linear speed bound, every axis (m/s).
MAX_SPEED_MPS = 100.0
#: Angular rate bound, every axis (rad/s; an MPU-6000 saturates at 35 rad/s).
MAX_RATE_RADPS = 100.0
#: Linear acceleration bound, every axis (m/s^2; the IMU saturates at 16 g = 157 m/s^2).
MAX_ACCEL_MPS2 = 1000.0
#: Angular acceleration bound of the reference (rad/s^2).
MAX_ANGULAR_ACC_RADPS2 = 1e4
#: Absolute pressure (Pa): vacuum to 20 km of sea water.
PRESSURE_RANGE_PA = (0.0, 2.5e8)
#: Largest variance accepted in a covariance entry that the core reads.
MAX_VARIANCE = 1e12
#: Tolerance on the squared norm of an orientation quaternion: | |q|^2 - 1 | <= this.
QUATERNION_NORM_TOL = 1e-3
#: Command bounds at the plant's input and the observer's (N, N m): the largest
#: ``limits.max_force_n`` / ``limits.max_torque_nm`` the controller accepts.
MAX_FORCE_N = 1e4
MAX_TORQUE_NM = 1e4
#: Fin angle bound of an actuator command (rad).
MAX_FIN_RAD = math.pi / 2
#: Observer gain message bounds: gain (1/s), dynamic gain B (-), innovation (m).
MAX_GAIN_PER_S = 1e9
MAX_DYNAMIC_GAIN = 1e10
MAX_INNOVATION_M = 1e5
#: Largest mission time in a reference (s).
MAX_TIME_FROM_START_S = 1e8

Reason = Optional[Tuple[str, str]]


def _bad(name: str, value: float) -> Tuple[str, str]:
    if _isfinite(value):
        return 'range', f'{name} = {value:.6g} out of range'
    return 'nonfinite', f'{name} = {value} not finite'


def _quat(q: Any, name: str) -> Reason:
    w, x, y, z = q.w, q.x, q.y, q.z
    n2 = w * w + x * x + y * y + z * z
    if not abs(n2 - 1.0) <= QUATERNION_NORM_TOL:
        for v in (w, x, y, z):
            if not _isfinite(v):
                return 'nonfinite', f'{name} = ({w}, {x}, {y}, {z}) not finite'
        return 'range', f'{name} is not a unit quaternion (|q|^2 = {n2:.6g})'
    return None


def _vec(v: Any, bound: float, name: str) -> Reason:
    x, y, z = v.x, v.y, v.z
    if not (-bound <= x <= bound):
        return _bad(name + '.x', x)
    if not (-bound <= y <= bound):
        return _bad(name + '.y', y)
    if not (-bound <= z <= bound):
        return _bad(name + '.z', z)
    return None


def _variance(v: float, name: str) -> Reason:
    if not (0.0 <= v <= MAX_VARIANCE):
        return _bad(name, v)
    return None


def check_odometry(msg: Any) -> Reason:
    """Check a ``nav_msgs/Odometry`` (truth, estimate): pose, orientation, twist."""
    pos = msg.pose.pose.position
    if not (-MAX_POSITION_M <= pos.x <= MAX_POSITION_M):
        return _bad('position.x', pos.x)
    if not (-MAX_POSITION_M <= pos.y <= MAX_POSITION_M):
        return _bad('position.y', pos.y)
    if not (DEPTH_RANGE_M[0] <= pos.z <= DEPTH_RANGE_M[1]):
        return _bad('position.z (depth)', pos.z)
    twist = msg.twist.twist
    return (_quat(msg.pose.pose.orientation, 'orientation')
            or _vec(twist.linear, MAX_SPEED_MPS, 'twist.linear')
            or _vec(twist.angular, MAX_RATE_RADPS, 'twist.angular'))


def check_pressure(msg: Any) -> Reason:
    """Check a ``sensor_msgs/FluidPressure``: absolute pressure and its variance."""
    p = msg.fluid_pressure
    if not (PRESSURE_RANGE_PA[0] <= p <= PRESSURE_RANGE_PA[1]):
        return _bad('fluid_pressure', p)
    return _variance(msg.variance, 'variance')


def check_imu(msg: Any) -> Reason:
    """Check a ``sensor_msgs/Imu``: orientation, rates, specific force, used covariances."""
    oc = msg.orientation_covariance
    return (_quat(msg.orientation, 'orientation')
            or _vec(msg.angular_velocity, MAX_RATE_RADPS, 'angular_velocity')
            or _vec(msg.linear_acceleration, MAX_ACCEL_MPS2, 'linear_acceleration')
            or _variance(oc[0], 'orientation_covariance[0]')
            or _variance(oc[8], 'orientation_covariance[8]')
            or _variance(msg.angular_velocity_covariance[0], 'angular_velocity_covariance[0]')
            or _variance(msg.linear_acceleration_covariance[0],
                         'linear_acceleration_covariance[0]'))


def check_velocity(msg: Any) -> Reason:
    """Check a ``geometry_msgs/TwistWithCovarianceStamped`` (DVL): velocity, variance."""
    return (_vec(msg.twist.twist.linear, MAX_SPEED_MPS, 'twist.linear')
            or _variance(msg.twist.covariance[0], 'twist.covariance[0]'))


def check_reference(msg: Any) -> Reason:
    """Check a one-point ``MultiDOFJointTrajectory``: structure, pose, rates, time."""
    if not msg.points:
        return 'structure', 'reference has no point'
    point = msg.points[0]
    if not (point.transforms and point.velocities and point.accelerations):
        return 'structure', 'reference point needs transforms, velocities and accelerations'
    if list(msg.joint_names[:1]) != [REFERENCE_JOINT]:
        return 'frame', f'reference joint {list(msg.joint_names)!r} is not {REFERENCE_JOINT!r}'
    tf, vel, acc = point.transforms[0], point.velocities[0], point.accelerations[0]
    z = tf.translation.z
    if not (DEPTH_RANGE_M[0] <= z <= DEPTH_RANGE_M[1]):
        return _bad('translation.z (depth)', z)
    t = point.time_from_start
    if not (0 <= t.sec <= MAX_TIME_FROM_START_S and t.nanosec < _NS):
        return 'range', f'time_from_start = {t.sec} s {t.nanosec} ns out of range'
    return (_quat(tf.rotation, 'rotation')
            or _vec(vel.linear, MAX_SPEED_MPS, 'velocities.linear')
            or _vec(vel.angular, MAX_RATE_RADPS, 'velocities.angular')
            or _vec(acc.linear, MAX_ACCEL_MPS2, 'accelerations.linear')
            or _vec(acc.angular, MAX_ANGULAR_ACC_RADPS2, 'accelerations.angular'))


def check_wrench(msg: Any) -> Reason:
    """Check a ``geometry_msgs/WrenchStamped`` command: force (N) and torque (N m)."""
    w = msg.wrench
    return _vec(w.force, MAX_FORCE_N, 'force') or _vec(w.torque, MAX_TORQUE_NM, 'torque')


def check_actuators(msg: Any) -> Reason:
    """Check a ``sensor_msgs/JointState`` command: joints present, fins and thrust in range."""
    names = list(msg.name)
    try:
        i_s, i_r, i_p = (names.index(n) for n in ACTUATOR_NAMES)
        fins = (msg.position[i_s], msg.position[i_r])
        thrust = msg.effort[i_p]
    except (ValueError, IndexError):
        return 'structure', (f'actuator command needs joints {ACTUATOR_NAMES} with position '
                             f'and effort; got names {names}')
    for name, v in zip(('stern_plane', 'rudder'), fins):
        if not (-MAX_FIN_RAD <= v <= MAX_FIN_RAD):
            return _bad(f'position[{name}]', v)
    if not (-MAX_FORCE_N <= thrust <= MAX_FORCE_N):
        return _bad('effort[propeller]', thrust)
    return None


def check_gain(msg: Any) -> Reason:
    """Check a ``geometry_msgs/Vector3Stamped`` observer gain: gain, B, innovation."""
    v = msg.vector
    if not (0.0 <= v.x <= MAX_GAIN_PER_S):
        return _bad('gain (vector.x)', v.x)
    if not (0.0 <= v.y <= MAX_DYNAMIC_GAIN):
        return _bad('dynamic gain (vector.y)', v.y)
    if not (-MAX_INNOVATION_M <= v.z <= MAX_INNOVATION_M):
        return _bad('innovation (vector.z)', v.z)
    return None


#: The value check of each input topic key.
CHECKS: Dict[str, Callable[[Any], Reason]] = {
    'truth': check_odometry, 'estimate': check_odometry, 'pressure': check_pressure,
    'imu': check_imu, 'velocity': check_velocity, 'reference': check_reference,
    'wrench': check_wrench, 'actuators': check_actuators, 'observer_gain': check_gain,
}

#: The kinds of rejection, as counted in :attr:`InputGuard.by_kind`.
KINDS = ('nonfinite', 'range', 'frame', 'backwards', 'future', 'structure')


class InputGuard:
    """
    Validation state of one stage's inputs: last accepted stamps, counters, reasons.

    Parameters
    ----------
    keys : tuple of str
        The stage's input topic keys.
    max_future_ns : int
        How far a stamp may lie after :attr:`clock_ns` (ns).

    Attributes
    ----------
    clock_ns : int
        The stage's clock (ns), -1 while unknown (no future check then).
    last_stamp_ns : dict
        Last accepted stamp per input (-1 before the first).
    last_seen_ns : dict
        When the last accepted message of each input arrived: :attr:`clock_ns` at that
        moment, or its stamp while the clock is unknown (-1 before the first). The
        watchdogs measure input ages from it, so a constant offset between the stamps
        and the node clock (a replayed bag, another machine's clock, sensor latency)
        does not make an input stale.
    accepted, rejected : dict
        Messages accepted / rejected per input.
    by_kind : dict
        Rejections per kind (:data:`KINDS`).
    last_reason : str
        ``'<key>: <reason>'`` of the last rejection ('' before any).
    total_rejected : int
        All rejections.

    """

    def __init__(self, keys: Tuple[str, ...], max_future_ns: int = _NS) -> None:
        self.keys = keys
        self.max_future_ns = int(max_future_ns)
        self.clock_ns = -1
        self._frames = {k: (topic(k).frame_id, topic(k).child_frame_id) for k in keys}
        self._checks = {k: CHECKS[k] for k in keys}
        self.last_stamp_ns: Dict[str, int] = dict.fromkeys(keys, -1)
        self.last_seen_ns: Dict[str, int] = dict.fromkeys(keys, -1)
        self.accepted: Dict[str, int] = dict.fromkeys(keys, 0)
        self.rejected: Dict[str, int] = dict.fromkeys(keys, 0)
        self.by_kind: Dict[str, int] = dict.fromkeys(KINDS, 0)
        self.last_reason = ''
        self.total_rejected = 0

    def check(self, key: str, msg: Any) -> int:
        """
        Return the stamp (ns) of a valid message of input ``key``, or -1 if rejected.

        A rejected message is counted (per input and per kind) and its reason kept in
        :attr:`last_reason`; an accepted one advances :attr:`last_stamp_ns`.
        """
        header = msg.header
        frame, child = self._frames[key]
        if header.frame_id != frame:
            return self._reject(key, 'frame', f'frame_id {header.frame_id!r} is not {frame!r}')
        if child and msg.child_frame_id != child:
            return self._reject(key, 'frame',
                                f'child_frame_id {msg.child_frame_id!r} is not {child!r}')
        reason = self._checks[key](msg)
        if reason is not None:
            return self._reject(key, *reason)
        st = header.stamp
        sec, nanosec = st.sec, st.nanosec
        if sec < 0 or nanosec >= _NS:
            return self._reject(key, 'backwards', f'malformed stamp {sec} s {nanosec} ns')
        stamp = sec * _NS + nanosec
        last = self.last_stamp_ns[key]
        if stamp < last:
            return self._reject(key, 'backwards', f'stamp {stamp * 1e-9:.9f} s went back '
                                f'from {last * 1e-9:.9f} s')
        clock = self.clock_ns
        if 0 <= clock < stamp - self.max_future_ns:
            return self._reject(key, 'future', f'stamp {stamp * 1e-9:.3f} s is '
                                f'{(stamp - clock) * 1e-9:.3f} s after the clock')
        self.last_stamp_ns[key] = stamp
        self.last_seen_ns[key] = clock if clock >= 0 else stamp
        self.accepted[key] += 1
        return stamp

    def now_ns(self, stamp_ns: int) -> int:
        """Return the clock if known, else ``stamp_ns`` (the time of the data at hand)."""
        return self.clock_ns if self.clock_ns >= 0 else stamp_ns

    def _reject(self, key: str, kind: str, text: str) -> int:
        self.rejected[key] += 1
        self.by_kind[kind] += 1
        self.total_rejected += 1
        self.last_reason = f'{key}: {text}'
        return -1
