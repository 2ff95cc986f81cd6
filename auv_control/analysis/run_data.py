"""
The recorded signals of a run, from a bag or collected in memory (ROS-free).

:class:`RunData` holds what :func:`auv_control.analysis.bag_metrics.analyze` needs, keyed
by header stamp (ns): the true state, the estimate, the reference, the commands, the
observer gain, the stamps and log times of every loop topic, the events, the diagnostics
and the run metadata, including the plant's actuator limits.

Two sources fill it through the same :meth:`RunCollector.add`, so a run analyzed in
memory and the same run's bag give the same numbers:

- :meth:`RunCollector.from_bag` reads a bag with the damage-tolerant scan of
  :mod:`auv_control.bag.scan` (a bag whose recorder was killed is read up to its last
  readable chunk) and decodes with the rosbags typestore;
- :meth:`RunCollector.attach` listens to a :class:`~auv_control.runner.HeadlessGraph`
  (the message objects are rclpy's; the fields read are the same). The log time of a
  message is the stamp of the tick that produced it, as the headless runner writes it
  into its bag.

Values are kept as plain float tuples per stamp (no per-message numpy), in the units of
the messages (m, rad, m/s, rad/s, N, N m).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
import os
from typing import Any, Dict, List, Mapping, Optional, Tuple

from auv_msgs_py.topics import ACTUATOR_NAMES, LOOP_RATE_HZ, topic, TOPICS
import yaml

from ..bag.scan import BagScan, decode, header_stamp_ns, scan_bag, YAML_LOADER
from ..bag.writer import BagError

#: Topic keys published once per loop tick (timed per tick of the true-state grid).
LOOP_KEYS: Tuple[str, ...] = tuple(k for k, t in TOPICS.items() if t.rate_hz == LOOP_RATE_HZ)
#: Run metadata keys kept in :attr:`RunData.run` (the long parameter YAML is left out).
RUN_KEYS: Tuple[str, ...] = ('mode', 'model', 'seed', 'controller', 'observer',
                             'auv_control.version', 'auv_control.reindex')
#: Actuator limits per plant model: command channel -> (plant parameter, scale to the
#: channel's unit). Channels are those of :data:`COMMAND_CHANNELS`.
ACTUATOR_LIMITS: Dict[str, Dict[str, Tuple[str, float]]] = {
    'leonard': {'force_z': ('leonard.max_heave_force_n', 1.0),
                'torque_z': ('leonard.max_yaw_torque_nm', 1.0)},
    'remus_dive': {'stern_plane': ('remus.max_fin_angle_deg', 1.0),
                   'rudder': ('remus.max_fin_angle_deg', 1.0),
                   'propeller': ('remus.max_thrust_n', 1.0)},
}
#: Command channels: (name, unit, source key, index in the stored tuple, scale to unit).
COMMAND_CHANNELS: Tuple[Tuple[str, str, str, int, float], ...] = (
    ('force_x', 'N', 'wrench', 0, 1.0), ('force_y', 'N', 'wrench', 1, 1.0),
    ('force_z', 'N', 'wrench', 2, 1.0), ('torque_x', 'N m', 'wrench', 3, 1.0),
    ('torque_y', 'N m', 'wrench', 4, 1.0), ('torque_z', 'N m', 'wrench', 5, 1.0),
    ('stern_plane', 'deg', 'actuators', 0, math.degrees(1.0)),
    ('rudder', 'deg', 'actuators', 1, math.degrees(1.0)),
    ('propeller', 'N', 'actuators', 2, 1.0))


@dataclass
class RunData:
    """
    A run's signals by header stamp (ns); see the module docstring.

    Attributes
    ----------
    stamps : dict
        ``{loop key: [(stamp_ns, log_ns), ...]}`` in arrival order.
    truth, estimate : dict
        ``{stamp: (depth m, heave m/s, yaw rad, yaw rate rad/s, pitch rad, pitch rate
        rad/s, surge m/s)}`` (the first message of each stamp).
    reference : dict
        ``{stamp: (depth m, yaw rad, surge m/s)}``.
    wrench : dict
        ``{stamp: (force x, y, z N, torque x, y, z N m)}``.
    actuators : dict
        ``{stamp: (stern plane rad, rudder rad, propeller thrust N)}``.
    gain : dict
        ``{stamp: (gain in use 1/s, dynamic gain B, innovation m)}``.
    events : list
        ``(stamp_ns, source, message, values)`` of every ``/auv/events`` status.
    statuses : list
        ``(name, level, message, values)`` of every ``/diagnostics`` status, in order.
    run : dict
        Run metadata (:data:`RUN_KEYS`).
    limits : dict
        Actuator limit per command channel, in the channel's unit (empty if unknown).
    notes : list of str
        What the reader had to skip or could not find.

    """

    stamps: Dict[str, List[Tuple[int, int]]] = field(
        default_factory=lambda: {k: [] for k in LOOP_KEYS})
    truth: Dict[int, Tuple[float, ...]] = field(default_factory=dict)
    estimate: Dict[int, Tuple[float, ...]] = field(default_factory=dict)
    reference: Dict[int, Tuple[float, float, float]] = field(default_factory=dict)
    wrench: Dict[int, Tuple[float, ...]] = field(default_factory=dict)
    actuators: Dict[int, Tuple[float, float, float]] = field(default_factory=dict)
    gain: Dict[int, Tuple[float, float, float]] = field(default_factory=dict)
    events: List[Tuple[int, str, str, Dict[str, str]]] = field(default_factory=list)
    statuses: List[Tuple[str, int, str, Dict[str, str]]] = field(default_factory=list)
    run: Dict[str, str] = field(default_factory=dict)
    limits: Dict[str, float] = field(default_factory=dict)
    notes: List[str] = field(default_factory=list)


def _euler(q: Any) -> Tuple[float, float]:
    """Return (pitch, yaw) in rad of a quaternion message (ZYX, as auv_msgs_py.convert)."""
    w, x, y, z = q.w, q.x, q.y, q.z
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return pitch, yaw


def _odometry(msg: Any) -> Tuple[float, ...]:
    pose, twist = msg.pose.pose, msg.twist.twist
    pitch, yaw = _euler(pose.orientation)
    return (float(pose.position.z), float(twist.linear.z), yaw, float(twist.angular.z), pitch,
            float(twist.angular.y), float(twist.linear.x))


def _reference(msg: Any) -> Tuple[float, float, float]:
    point = msg.points[0]
    tf = point.transforms[0]
    surge = float(point.velocities[0].linear.x) if len(point.velocities) else 0.0
    return float(tf.translation.z), _euler(tf.rotation)[1], surge


def _stamp(msg: Any) -> int:
    st = msg.header.stamp
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


def _level(status: Any) -> int:
    level = status.level
    return level[0] if isinstance(level, (bytes, bytearray)) else int(level)


def plant_limits(model: str, plant_params: Mapping[str, Any]) -> Dict[str, float]:
    """Return the actuator limit per command channel of a plant (see :data:`ACTUATOR_LIMITS`)."""
    out = {}
    for channel, (name, scale) in ACTUATOR_LIMITS.get(model, {}).items():
        if name in plant_params:
            out[channel] = float(plant_params[name]) * scale
    return out


class RunCollector:
    """Fills a :class:`RunData` from a bag or from a running headless graph."""

    def __init__(self) -> None:
        self._data = RunData()
        self._log_ns = 0
        self._custom: Dict[str, str] = {}
        self._run_info: Optional[str] = None
        self._plant_params: Optional[Mapping[str, Any]] = None
        self._names = {topic(k).name: k for k in TOPICS}
        self.skipped = 0

    # -- sources ---------------------------------------------------------------------------
    @classmethod
    def from_bag(cls, path: str | os.PathLike) -> Tuple[RunData, BagScan]:
        """
        Read a bag into a :class:`RunData`; return it with the bag's scan.

        Raises
        ------
        BagError
            If the bag is missing, holds no MCAP file or a file is not MCAP.

        """
        col = cls()

        def on_message(name: str, msg_type: str, log_ns: int, data: bytes) -> None:
            key = col._names.get(name)
            if key is None:
                return
            try:
                if key in ('pressure', 'imu', 'velocity'):  # only their timing is used
                    col._data.stamps[key].append((header_stamp_ns(data), log_ns))
                    return
                col.add(key, decode(data, msg_type), log_ns)
            except (BagError, ValueError, AttributeError, IndexError, TypeError):
                col.skipped += 1

        scan = scan_bag(path, on_message)
        col._custom = scan.custom_data()
        if col.skipped:
            col._data.notes.append(f'{col.skipped} messages could not be decoded and were '
                                   'skipped')
        return col.data(), scan

    def attach(self, graph: Any) -> None:
        """
        Listen to every topic of a :class:`~auv_control.runner.HeadlessGraph`.

        Call before ``graph.run``. The run metadata and actuator limits come from the
        graph's stage parameters.
        """
        from .. import __version__

        params = {name: stage.params for name, stage in graph.stages.items()}
        plant = params.get('plant', {})
        self._custom = {'auv_control.version': __version__, 'mode': 'sim',
                        'model': str(plant.get('model', '')),
                        'seed': str(plant.get('seed', '')),
                        'controller': str(params.get('controller', {}).get('controller', '')),
                        'observer': str(params.get('observer', {}).get('observer', ''))}
        self._plant_params = plant
        for key in TOPICS:
            if key in graph.routes:
                graph.routes[key].append(self._listener(key))

    def _listener(self, key: str) -> Any:
        def listen(msg: Any) -> list:
            if key == 'truth':  # the first message of each tick: its stamp is the log time
                self._log_ns = _stamp(msg)
            self.add(key, msg, self._log_ns)
            return []
        return listen

    # -- the one path every message takes --------------------------------------------------
    def add(self, key: str, msg: Any, log_ns: int) -> None:
        """Add one message of topic ``key`` logged at ``log_ns``."""
        d = self._data
        if key in d.stamps:
            stamp = _stamp(msg)
            d.stamps[key].append((stamp, log_ns))
            if key == 'truth':
                d.truth.setdefault(stamp, _odometry(msg))
            elif key == 'estimate':
                d.estimate.setdefault(stamp, _odometry(msg))
            elif key == 'reference':
                d.reference.setdefault(stamp, _reference(msg))
            elif key == 'wrench':
                f, t = msg.wrench.force, msg.wrench.torque
                d.wrench.setdefault(stamp, (float(f.x), float(f.y), float(f.z), float(t.x),
                                            float(t.y), float(t.z)))
            elif key == 'actuators':
                names = list(msg.name)
                i_s, i_r, i_p = (names.index(n) for n in ACTUATOR_NAMES)
                d.actuators.setdefault(stamp, (float(msg.position[i_s]),
                                               float(msg.position[i_r]),
                                               float(msg.effort[i_p])))
            elif key == 'observer_gain':
                v = msg.vector
                d.gain.setdefault(stamp, (float(v.x), float(v.y), float(v.z)))
        elif key == 'events':
            stamp = _stamp(msg)
            for st in msg.status:
                d.events.append((stamp, st.name, st.message,
                                 {kv.key: kv.value for kv in st.values}))
        elif key == 'diagnostics':
            for st in msg.status:
                d.statuses.append((st.name, _level(st), st.message,
                                   {kv.key: kv.value for kv in st.values}))
        elif key == 'run_info':
            self._run_info = msg.data

    def data(self) -> RunData:
        """Return the collected :class:`RunData` (run metadata and limits resolved)."""
        d = self._data
        info: Dict[str, Any] = {}
        if self._run_info:
            try:
                loaded = yaml.load(self._run_info, Loader=YAML_LOADER)
                info = loaded if isinstance(loaded, dict) else {}
            except yaml.YAMLError:
                info = {}
        custom = dict(self._custom)
        if not custom and info:  # a bag without custom_data: the recorder's mapping
            custom = {'mode': 'launch', **{k: str(info[k]) for k in ('model', 'seed')
                                           if k in info}}
        run = {k: str(custom[k]) for k in RUN_KEYS if custom.get(k) not in (None, '')}
        # graph bags: the laws in use at the start, from the first diagnostics naming them
        for name, _, message, values in d.statuses:
            if 'controller' in run and 'observer' in run:
                break
            node = name.rsplit(': ', 1)[-1]  # 'controller' or 'controller: controller'
            if node == 'controller' and 'law' in values:
                run.setdefault('controller', values['law'])
            elif node == 'observer' and message:
                run.setdefault('observer', message)
        d.run = run
        plant = self._plant_params if self._plant_params is not None else \
            info.get('parameters') if isinstance(info.get('parameters'), dict) else {}
        d.limits = plant_limits(run.get('model', str(info.get('model', ''))), plant)
        return d
