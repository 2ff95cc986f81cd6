"""
The recorded signals of a run, as columns, from a bag or collected in memory (ROS-free).

:class:`RunData` holds what :func:`auv_control.analysis.bag_metrics.analyze` needs as
numpy columns keyed by header stamp (ns): the true state, the estimate, the reference,
the commands, the observer gain, the stamps and log times of every loop topic, the
events, the diagnostics and the run metadata, including the plant's actuator limits.

Every loop topic is reduced to the same *raw row*: the float64 fields of
:data:`FIELDS` (e.g. the odometry's position z, orientation quaternion and twist), read
from the message exactly as stored; :func:`signal_columns` turns the raw rows into the
signals (depth, yaw, pitch, ...) with one vectorized function. Three sources fill the
raw rows, so they give bit-identical data:

- :meth:`RunCollector.from_bag` (the fast path, default): the damage-tolerant scan of
  :mod:`auv_control.bag.scan` hands over each chunk's payloads as offsets
  (:class:`~auv_control.bag.scan.MessageBlock`), and
  :class:`~auv_control.bag.reader.TopicColumns` reads the fields with numpy at byte
  offsets verified against rosbags (a bag whose recorder was killed is read up to its
  last readable chunk). Events, diagnostics and the run info are few and decoded one
  by one with rosbags;
- ``RunCollector.from_bag(path, fast=False)``: every message decoded with rosbags (the
  reference the fast path is tested against);
- :meth:`RunCollector.attach` listens to a :class:`~auv_control.runner.HeadlessGraph`
  (rclpy message objects, the same fields). The log time of a message is the stamp of
  the tick that produced it, as the headless runner writes it into its bag.

Units are those of the messages (m, rad, m/s, rad/s, N, N m).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
import os
from typing import (Any, Callable, Dict, Iterator, List, Mapping, Optional, Sequence,
                    Tuple)

from auv_msgs_py.topics import ACTUATOR_NAMES, LOOP_RATE_HZ, topic, TOPICS
import numpy as np
import yaml

from ..bag.reader import diagnostic_array, FieldPath, message_row, TopicColumns
from ..bag.scan import BagScan, decode, FileScan, MessageBlock, scan_bag, YAML_LOADER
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
#: Command channels: (name, unit, source key, column in the signal, scale to unit).
COMMAND_CHANNELS: Tuple[Tuple[str, str, str, int, float], ...] = (
    ('force_x', 'N', 'wrench', 0, 1.0), ('force_y', 'N', 'wrench', 1, 1.0),
    ('force_z', 'N', 'wrench', 2, 1.0), ('torque_x', 'N m', 'wrench', 3, 1.0),
    ('torque_y', 'N m', 'wrench', 4, 1.0), ('torque_z', 'N m', 'wrench', 5, 1.0),
    ('stern_plane', 'deg', 'actuators', 0, math.degrees(1.0)),
    ('rudder', 'deg', 'actuators', 1, math.degrees(1.0)),
    ('propeller', 'N', 'actuators', 2, 1.0))


def _paths(*paths: FieldPath) -> Callable[[Any], List[Tuple[FieldPath, Optional[float]]]]:
    fixed = [(p, None) for p in paths]
    return lambda msg: fixed


def _odometry_fields() -> Callable[[Any], List[Tuple[FieldPath, Optional[float]]]]:
    pose, twist = ('pose', 'pose'), ('twist', 'twist')
    return _paths(pose + ('position', 'z'), *(pose + ('orientation', c) for c in 'wxyz'),
                  twist + ('linear', 'z'), twist + ('angular', 'z'), twist + ('angular', 'y'),
                  twist + ('linear', 'x'))


def _reference_fields(msg: Any) -> List[Tuple[FieldPath, Optional[float]]]:
    tf = ('points', 0, 'transforms', 0)
    return [(tf + ('translation', 'z'), None),
            *((tf + ('rotation', c), None) for c in 'wxyz'),
            (('points', 0, 'velocities', 0, 'linear', 'x'), 0.0)]  # no velocity: 0 m/s


def _actuator_fields(msg: Any) -> List[Tuple[FieldPath, Optional[float]]]:
    names = list(msg.name)
    i_s, i_r, i_p = (names.index(n) for n in ACTUATOR_NAMES)  # ValueError: not a command
    return [(('position', i_s), None), (('position', i_r), None), (('effort', i_p), None)]


#: The raw row of each loop topic: ``(spec, width)`` (see :data:`~auv_control.bag.reader.
#: FieldSpec`). Topics with no field (sensors) give only their stamps, for the timing.
FIELDS: Dict[str, Tuple[Callable[[Any], Sequence[Tuple[FieldPath, Optional[float]]]], int]] = {
    'truth': (_odometry_fields(), 9), 'estimate': (_odometry_fields(), 9),
    'reference': (_reference_fields, 6),
    'wrench': (_paths(*((('wrench', g, c)) for g in ('force', 'torque') for c in 'xyz')), 6),
    'actuators': (_actuator_fields, 3),
    'observer_gain': (_paths(('vector', 'x'), ('vector', 'y'), ('vector', 'z')), 3),
    **{k: (_paths(), 0) for k in LOOP_KEYS if k not in (
        'truth', 'estimate', 'reference', 'wrench', 'actuators', 'observer_gain')}}


def _yaw_pitch(q: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Return (yaw, pitch) in rad of quaternion columns w, x, y, z (ZYX, as convert)."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return yaw, pitch


def signal_columns(key: str, raw: np.ndarray) -> np.ndarray:
    """
    Return the signal columns of a loop topic from its raw rows (see :class:`RunData`).

    truth, estimate: depth m, heave m/s, yaw rad, yaw rate rad/s, pitch rad, pitch rate
    rad/s, surge m/s; reference: depth m, yaw rad, surge m/s; wrench, actuators,
    observer_gain: the raw row.
    """
    if key in ('truth', 'estimate'):
        yaw, pitch = _yaw_pitch(raw[:, 1:5])
        return np.column_stack([raw[:, 0], raw[:, 5], yaw, raw[:, 6], pitch, raw[:, 7],
                                raw[:, 8]])
    if key == 'reference':
        return np.column_stack([raw[:, 0], _yaw_pitch(raw[:, 1:5])[0], raw[:, 5]])
    return raw


class Signal(Mapping[int, Tuple[float, ...]]):
    """
    Samples of a signal by header stamp: sorted unique stamps, one row of values each.

    It is also a read-only mapping ``{stamp ns: tuple of values}`` (iteration in stamp
    order). Where a stamp came more than once, the first message's row is kept.

    Attributes
    ----------
    stamp_ns : numpy.ndarray
        Sorted unique stamps (int64 ns).
    values : numpy.ndarray
        One row per stamp (float64, ``(n, columns)``).

    """

    def __init__(self, stamp_ns: np.ndarray, values: np.ndarray) -> None:
        self.stamp_ns = np.asarray(stamp_ns, dtype=np.int64)
        values = np.asarray(values, dtype=np.float64)
        self.values = values.reshape(len(self.stamp_ns), -1) if values.ndim != 2 else values
        self._index: Optional[Dict[int, int]] = None

    @classmethod
    def first_per_stamp(cls, stamp_ns: np.ndarray, values: np.ndarray) -> 'Signal':
        """Return the signal of messages in arrival order (the first of each stamp kept)."""
        stamp_ns = np.asarray(stamp_ns, dtype=np.int64)
        if np.all(stamp_ns[1:] > stamp_ns[:-1]):  # the usual case: nothing to sort
            return cls(stamp_ns, values)
        unique, first = np.unique(stamp_ns, return_index=True)
        return cls(unique, np.asarray(values)[first])

    def _lookup(self) -> Dict[int, int]:
        if self._index is None:
            self._index = {s: i for i, s in enumerate(self.stamp_ns.tolist())}
        return self._index

    def __getitem__(self, stamp: int) -> Tuple[float, ...]:
        """Return the row of a stamp as a tuple of floats."""
        return tuple(self.values[self._lookup()[stamp]].tolist())

    def __contains__(self, stamp: object) -> bool:
        """Return whether a stamp has a sample."""
        return stamp in self._lookup()

    def __iter__(self) -> Iterator[int]:
        """Iterate over the stamps in order."""
        return iter(self.stamp_ns.tolist())

    def __len__(self) -> int:
        """Return the number of stamps."""
        return len(self.stamp_ns)


def _empty(width: int) -> Signal:
    return Signal(np.zeros(0, np.int64), np.zeros((0, width)))


@dataclass
class RunData:
    """
    A run's signals by header stamp (ns); see the module docstring.

    Attributes
    ----------
    stamps : dict
        ``{loop key: (stamps ns, log times ns)}``, int64 arrays in arrival order.
    truth, estimate : Signal
        Depth m, heave m/s, yaw rad, yaw rate rad/s, pitch rad, pitch rate rad/s, surge
        m/s.
    reference : Signal
        Depth m, yaw rad, surge m/s.
    wrench : Signal
        Force x, y, z N, torque x, y, z N m.
    actuators : Signal
        Stern plane rad, rudder rad, propeller thrust N.
    gain : Signal
        Gain in use 1/s, dynamic gain B, innovation m.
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
    read : dict
        How the loop topics were read: ``{'vectorized': n, 'decoded': n, 'failed': n,
        'layouts': n}`` (bags only).

    """

    stamps: Dict[str, Tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    truth: Signal = field(default_factory=lambda: _empty(7))
    estimate: Signal = field(default_factory=lambda: _empty(7))
    reference: Signal = field(default_factory=lambda: _empty(3))
    wrench: Signal = field(default_factory=lambda: _empty(6))
    actuators: Signal = field(default_factory=lambda: _empty(3))
    gain: Signal = field(default_factory=lambda: _empty(3))
    events: List[Tuple[int, str, str, Dict[str, str]]] = field(default_factory=list)
    statuses: List[Tuple[str, int, str, Dict[str, str]]] = field(default_factory=list)
    run: Dict[str, str] = field(default_factory=dict)
    limits: Dict[str, float] = field(default_factory=dict)
    notes: List[str] = field(default_factory=list)
    read: Dict[str, int] = field(default_factory=dict)

    @classmethod
    def from_bag(cls, path: str | os.PathLike, progress: Optional[Callable[[int, int], None]]
                 = None, fast: bool = True) -> Tuple['RunData', BagScan]:
        """Read a bag: :meth:`RunCollector.from_bag`."""
        return RunCollector.from_bag(path, progress, fast)


#: :meth:`RunData.from_bag`'s report of what was read and lost (per file: messages,
#: chunks, where and why reading stopped, bytes lost).
ReadReport = BagScan
_SIGNAL_ATTR = {'truth': 'truth', 'estimate': 'estimate', 'reference': 'reference',
                'wrench': 'wrench', 'actuators': 'actuators', 'observer_gain': 'gain'}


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
        self._rows: Dict[str, Tuple[List[int], List[int], List[List[float]]]] = {
            k: ([], [], []) for k in LOOP_KEYS}
        self._columns: Dict[str, TopicColumns] = {}
        self.skipped = 0

    # -- sources ---------------------------------------------------------------------------
    @classmethod
    def from_bag(cls, path: str | os.PathLike,
                 progress: Optional[Callable[[int, int], None]] = None, fast: bool = True
                 ) -> Tuple[RunData, BagScan]:
        """
        Read a bag into a :class:`RunData`; return it with the bag's scan.

        Parameters
        ----------
        path : path
            Bag directory or ``.mcap`` file.
        progress : callable, optional
            ``progress(bytes read, bytes in all files)``.
        fast : bool
            Read the loop topics with the vectorized path (False: decode every message
            with rosbags; the same result, slower).

        Raises
        ------
        BagError
            If the bag is missing, holds no MCAP file or a file is not MCAP.

        """
        col = cls()
        if fast:
            scan = scan_bag(path, on_block=col._on_block, progress=progress)
        else:
            def on_message(name: str, msg_type: str, log_ns: int, data: bytes) -> None:
                key = col._names.get(name)
                if key in FIELDS:
                    col._topic_columns(key, msg_type).add_message(data, log_ns)
                elif key is not None:
                    col._decode_other(key, msg_type, data, log_ns)
            scan = scan_bag(path, on_message, progress=progress)
        col._custom = scan.custom_data()
        return col.data(), scan

    def _topic_columns(self, key: str, msg_type: str) -> TopicColumns:
        cols = self._columns.get(key)
        if cols is None:
            spec, width = FIELDS[key]
            cols = self._columns[key] = TopicColumns(msg_type, spec, width)
        return cols

    def _on_block(self, scan: FileScan, block: MessageBlock) -> None:
        for cid in np.flatnonzero(np.bincount(block.channel_id)).tolist():
            ch = scan.channels[cid]
            key = self._names.get(ch.topic)
            if key is None:
                continue
            rows = np.flatnonzero(block.channel_id == cid)
            msg_type = scan.schema_name(cid)
            if key in FIELDS:
                cols = self._topic_columns(key, msg_type)
                if cols.msg_type == msg_type:
                    cols.add_payloads(block.data, block.offset[rows], block.size[rows],
                                      block.log_ns[rows])
                else:
                    self.skipped += len(rows)
            elif key in ('events', 'diagnostics'):
                for i in rows.tolist():
                    data = block.payload(i)
                    try:
                        self._statuses(key, *diagnostic_array(data))
                    except ValueError:  # not the graph's layout: rosbags decides
                        self._decode_other(key, msg_type, data, int(block.log_ns[i]))
            else:
                for i in rows.tolist():
                    self._decode_other(key, msg_type, block.payload(i), int(block.log_ns[i]))

    def _decode_other(self, key: str, msg_type: str, data: bytes, log_ns: int) -> None:
        try:
            self.add(key, decode(data, msg_type), log_ns)
        except (BagError, ValueError, AttributeError, IndexError, TypeError):
            self.skipped += 1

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
                st = msg.header.stamp
                self._log_ns = int(st.sec) * 1_000_000_000 + int(st.nanosec)
            self.add(key, msg, self._log_ns)
            return []
        return listen

    # -- one message -----------------------------------------------------------------------
    def add(self, key: str, msg: Any, log_ns: int) -> None:
        """
        Add one message object (rosbags' or rclpy's) of topic ``key`` logged at ``log_ns``.

        Raises
        ------
        ValueError, IndexError, AttributeError
            If a loop message lacks a field of its raw row (nothing is added).

        """
        if key in FIELDS:
            stamp, row = message_row(msg, FIELDS[key][0])
            stamps, logs, rows = self._rows[key]
            stamps.append(stamp)
            logs.append(log_ns)
            rows.append(row)
        elif key in ('events', 'diagnostics'):
            st = msg.header.stamp
            self._statuses(key, int(st.sec) * 1_000_000_000 + int(st.nanosec),
                           [(s.name, _level(s), s.message,
                             {kv.key: kv.value for kv in s.values}) for s in msg.status])
        elif key == 'run_info':
            self._run_info = msg.data

    def _statuses(self, key: str, stamp: int,
                  statuses: List[Tuple[str, int, str, Dict[str, str]]]) -> None:
        d = self._data
        if key == 'events':
            d.events += [(stamp, name, message, values)
                         for name, _, message, values in statuses]
        else:
            d.statuses += statuses

    def _raw(self, key: str) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return (stamps, logs, raw rows) of a loop topic from every source, in order."""
        width = FIELDS[key][1]
        parts = []
        if key in self._columns:
            parts.append(self._columns[key].result())
        stamps, logs, rows = self._rows[key]
        if stamps:
            parts.append((np.asarray(stamps, np.int64), np.asarray(logs, np.int64),
                          np.asarray(rows, np.float64).reshape(len(stamps), width)))
        if not parts:
            return (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, width)))
        if len(parts) == 1:
            return parts[0]
        return tuple(np.concatenate([p[i] for p in parts]) for i in range(3))  # type: ignore

    def data(self) -> RunData:
        """Return the collected :class:`RunData` (run metadata and limits resolved)."""
        d = self._data
        for key in LOOP_KEYS:
            stamps, logs, raw = self._raw(key)
            if len(stamps):
                d.stamps[key] = (stamps, logs)
            if key in _SIGNAL_ATTR:
                setattr(d, _SIGNAL_ATTR[key],
                        Signal.first_per_stamp(stamps, signal_columns(key, raw)))
        if self._columns:
            cols = self._columns.values()
            d.read = {'vectorized': sum(c.fast for c in cols),
                      'decoded': sum(c.slow for c in cols),
                      'failed': sum(c.failed for c in cols),
                      'layouts': sum(c.layouts for c in cols)}
        skipped = self.skipped + d.read.get('failed', 0)
        if skipped:
            d.notes.append(f'{skipped} messages could not be decoded and were skipped')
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
