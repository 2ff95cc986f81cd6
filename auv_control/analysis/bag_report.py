r"""
What a recorded run did: tracking, estimation, effort and timing from a bag (ROS-free).

:func:`analyze_bag` reads a bag written by the graph (``auv launch``) or by ``auv sim``,
complete or not (it reads with :mod:`auv_control.bag.scan`, so a bag whose recorder was
killed is analyzed up to its last readable chunk, and the report says so), and computes:

- **tracking**: truth minus reference of the same header stamp, per axis (depth m, yaw
  deg wrapped to (-180, 180], surge m/s): samples, RMSE, mean (bias), max \|e\|, final
  e, and IAE :math:`\sum_k |e_k| T` (unit s);
- **estimation**: estimate minus truth of the same stamp, per state (depth, heave, yaw,
  yaw rate, pitch, pitch rate, surge), same statistics;
- **effort**: per command channel (wrench force and torque components in N and N m;
  fin angles in deg and propeller thrust in N): RMS, max \|u\|, and the variation rate
  :math:`\sum_k |u_k - u_{k-1}| / t_\mathrm{window}` (unit/s), which chattering laws
  make large;
- **observer**: gain in use (first, last, min, max, 1/s), dynamic gain B (last), RMS of
  the output innovation (m);
- **timing** over the whole bag, per loop topic: messages, ticks of the true-state grid
  it did not answer (no message with that stamp), duplicated stamps, the largest stamp
  gap (ms), the *age* (log time minus header stamp, ms; the recorder's clock against
  the stamping node's, so 0 in ``auv sim`` bags and the transport delay in real-time
  graph bags) and the *delay after truth* (log time minus the log time of the true state
  of the same stamp, ms: both on the recorder's clock, so the sensing-estimation-control
  chain's latency without any clock offset);
- **events** (``/auv/events``) and the worst level and last message of every
  ``/diagnostics`` status.

An axis or channel is reported only when it is not identically zero in the window
(Leonard has no surge, the REMUS dive plane no yaw, the normal forms neither). Times are
seconds from the first true-state stamp. The period is the median true-state stamp step.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
import math
import os
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

from auv_msgs_py.topics import ACTUATOR_NAMES, LOOP_RATE_HZ, topic, TOPICS
import numpy as np

from ..bag.scan import decode, header_stamp_ns, scan_bag
from ..bag.writer import BagError

_NS = 1_000_000_000
#: Topic keys published once per loop tick (timed per tick of the true-state grid).
LOOP_KEYS: Tuple[str, ...] = tuple(k for k, t in TOPICS.items() if t.rate_hz == LOOP_RATE_HZ)
#: Keys of the run metadata shown in reports (the long parameter YAML is left out).
RUN_KEYS: Tuple[str, ...] = ('mode', 'model', 'seed', 'controller', 'observer',
                             'auv_control.version', 'auv_control.reindex')


@dataclass
class AxisError:
    """Statistics of an error signal over the window (units in ``unit``)."""

    axis: str
    unit: str
    samples: int
    rmse: float
    mean: float
    max_abs: float
    final: float
    iae: float


@dataclass
class EffortStat:
    """Statistics of one command channel over the window."""

    channel: str
    unit: str
    samples: int
    rms: float
    max_abs: float
    variation_per_s: float


@dataclass
class TopicTiming:
    """Timing of one loop topic over the whole bag (ms)."""

    topic: str
    messages: int
    missing: int
    duplicates: int
    max_gap_ms: float
    age_p50_ms: float
    age_max_ms: float
    delay_p50_ms: float
    delay_p95_ms: float
    delay_max_ms: float


@dataclass
class Event:
    """One status of an ``/auv/events`` message."""

    t_s: float
    source: str
    message: str
    values: Dict[str, str] = field(default_factory=dict)


@dataclass
class StatusSummary:
    """One ``/diagnostics`` status name over the bag."""

    name: str
    reports: int
    worst_level: int
    last_message: str
    last_values: Dict[str, str] = field(default_factory=dict)


@dataclass
class BagReport:
    """The analysis of one bag (see the module docstring)."""

    path: str
    complete: bool
    notes: List[str]
    run: Dict[str, str]
    period_s: float
    ticks: int
    missing_ticks: int
    span_s: float
    window_s: Tuple[float, float]
    tracking: List[AxisError]
    estimation: List[AxisError]
    effort: List[EffortStat]
    observer: Dict[str, float]
    timing: List[TopicTiming]
    events: List[Event]
    statuses: List[StatusSummary]
    #: Time series of the window for plots, ``{panel: {'t_s': [...], line: [...]}}`` in
    #: the units of the tables (not part of :meth:`to_dict`).
    series: Dict[str, Dict[str, List[float]]] = field(default_factory=dict, repr=False)

    def axis(self, name: str, estimation: bool = False) -> Optional[AxisError]:
        """Return the tracking (or estimation) statistics of an axis, or None."""
        for a in self.estimation if estimation else self.tracking:
            if a.axis == name:
                return a
        return None

    def to_dict(self) -> Dict[str, Any]:
        """Return the report as JSON-ready data (NaN and infinities become None)."""
        data = asdict(self)
        data.pop('series')
        return _finite(data)


def _finite(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


def _euler(q: Any) -> Tuple[float, float]:
    """Return (pitch, yaw) in rad of a quaternion message (ZYX, as auv_msgs_py.convert)."""
    w, x, y, z = q.w, q.x, q.y, q.z
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return pitch, yaw


#: Odometry fields compared in estimation: (axis, unit, scale to unit, angle?)
_STATE_AXES: Tuple[Tuple[str, str, float, bool], ...] = (
    ('depth', 'm', 1.0, False), ('heave', 'm/s', 1.0, False),
    ('yaw', 'deg', math.degrees(1.0), True), ('yaw rate', 'deg/s', math.degrees(1.0), False),
    ('pitch', 'deg', math.degrees(1.0), True),
    ('pitch rate', 'deg/s', math.degrees(1.0), False), ('surge', 'm/s', 1.0, False))


def _odometry(msg: Any) -> Tuple[float, ...]:
    pose, twist = msg.pose.pose, msg.twist.twist
    pitch, yaw = _euler(pose.orientation)
    return (pose.position.z, twist.linear.z, yaw, twist.angular.z, pitch, twist.angular.y,
            twist.linear.x)


def _reference(msg: Any) -> Tuple[float, float, float]:
    """Return (depth m, yaw rad, surge m/s) of a reference message."""
    if not msg.points or not msg.points[0].transforms:
        raise BagError('a reference message has no point')
    point = msg.points[0]
    tf = point.transforms[0]
    surge = point.velocities[0].linear.x if point.velocities else 0.0
    return tf.translation.z, _euler(tf.rotation)[1], surge


def _wrap(a: np.ndarray) -> np.ndarray:
    return np.arctan2(np.sin(a), np.cos(a))


def error_stats(axis: str, unit: str, errors: Sequence[float], period_s: float) -> AxisError:
    """
    Return the statistics of an error sequence.

    Parameters
    ----------
    axis, unit : str
        Labels.
    errors : sequence of float
        The errors, in ``unit``, one per tick, in time order.
    period_s : float
        Tick period (s), for the IAE.

    """
    e = np.asarray(errors, dtype=float)
    if not e.size:
        nan = float('nan')
        return AxisError(axis, unit, 0, nan, nan, nan, nan, nan)
    return AxisError(axis, unit, int(e.size), float(np.sqrt(np.mean(e * e))),
                     float(np.mean(e)), float(np.max(np.abs(e))), float(e[-1]),
                     float(np.sum(np.abs(e)) * period_s))


def effort_stats(channel: str, unit: str, values: Sequence[float], window_s: float
                 ) -> EffortStat:
    """Return RMS, largest magnitude and variation rate (unit/s over ``window_s``)."""
    u = np.asarray(values, dtype=float)
    if not u.size:
        nan = float('nan')
        return EffortStat(channel, unit, 0, nan, nan, nan)
    var = float(np.sum(np.abs(np.diff(u)))) / window_s if window_s > 0 else float('nan')
    return EffortStat(channel, unit, int(u.size), float(np.sqrt(np.mean(u * u))),
                      float(np.max(np.abs(u))), var)


def _pct(values: List[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float('nan')


class _Collector:
    """Accumulates what the analysis needs while the bag is scanned (plain Python lists)."""

    def __init__(self) -> None:
        self.names = {k: topic(k).name for k in TOPICS}
        self.by_name = {v: k for k, v in self.names.items()}
        self.stamps: Dict[str, List[Tuple[int, int]]] = {k: [] for k in LOOP_KEYS}
        self.truth: Dict[int, Tuple[float, ...]] = {}
        self.estimate: Dict[int, Tuple[float, ...]] = {}
        self.reference: Dict[int, Tuple[float, float, float]] = {}
        self.wrench: Dict[int, Tuple[float, ...]] = {}
        self.actuators: Dict[int, Tuple[float, float, float]] = {}
        self.gain: Dict[int, Tuple[float, float, float]] = {}
        self.events: List[Tuple[int, Any]] = []
        self.diagnostics: List[Any] = []
        self.run_info: Optional[str] = None
        self.undecodable = 0

    def __call__(self, name: str, msg_type: str, log_ns: int, data: bytes) -> None:
        key = self.by_name.get(name)
        if key is None:
            return
        try:
            if key in self.stamps:
                stamp = header_stamp_ns(data)
                self.stamps[key].append((stamp, log_ns))
                if key in ('pressure', 'imu', 'velocity'):
                    return
                msg: Any = decode(data, msg_type)
                self._value(key, stamp, msg)
            elif key in ('events', 'diagnostics', 'run_info'):
                msg = decode(data, msg_type)
                if key == 'events':
                    self.events.append((header_stamp_ns(data), msg))
                elif key == 'diagnostics':
                    self.diagnostics.append(msg)
                else:
                    self.run_info = msg.data
        except (BagError, ValueError, AttributeError, IndexError):
            self.undecodable += 1

    def _value(self, key: str, stamp: int, msg: Any) -> None:
        if key == 'truth':
            self.truth.setdefault(stamp, _odometry(msg))
        elif key == 'estimate':
            self.estimate.setdefault(stamp, _odometry(msg))
        elif key == 'reference':
            self.reference.setdefault(stamp, _reference(msg))
        elif key == 'wrench':
            f, t = msg.wrench.force, msg.wrench.torque
            self.wrench.setdefault(stamp, (f.x, f.y, f.z, t.x, t.y, t.z))
        elif key == 'actuators':
            names = list(msg.name)
            i_s, i_r, i_p = (names.index(n) for n in ACTUATOR_NAMES)
            self.actuators.setdefault(stamp, (msg.position[i_s], msg.position[i_r],
                                              msg.effort[i_p]))
        elif key == 'observer_gain':
            v = msg.vector
            self.gain.setdefault(stamp, (v.x, v.y, v.z))


def _grid(stamps: Sequence[int]) -> Tuple[int, int]:
    """Return (period ns, missing ticks) of a sorted, unique stamp sequence."""
    if len(stamps) < 2:
        return 0, 0
    d = np.diff(np.asarray(stamps, dtype=np.int64))
    period = int(np.median(d))
    missing = int(np.sum(np.maximum(np.rint(d / period).astype(np.int64) - 1, 0)))
    return period, missing


def _timing(col: _Collector, truth_log: Mapping[int, int], ticks: Sequence[int]
            ) -> List[TopicTiming]:
    out = []
    tick_set = set(ticks)
    for key in LOOP_KEYS:
        pairs = col.stamps[key]
        if not pairs:
            continue
        stamps = [s for s, _ in pairs]
        unique = sorted(set(stamps))
        gaps = np.diff(np.asarray(unique, dtype=np.int64)) if len(unique) > 1 else []
        ages = [(log - s) * 1e-6 for s, log in pairs]
        delays = [(log - truth_log[s]) * 1e-6 for s, log in pairs if s in truth_log]
        out.append(TopicTiming(
            key, len(pairs), len(tick_set - set(unique)), len(stamps) - len(unique),
            float(np.max(gaps)) * 1e-6 if len(gaps) else float('nan'),
            _pct(ages, 50), max(ages), _pct(delays, 50), _pct(delays, 95),
            max(delays) if delays else float('nan')))
    return out


def _present(*columns: Sequence[float]) -> bool:
    return any(abs(v) > 1e-12 for c in columns for v in c)


def _run(custom: Mapping[str, str], col: _Collector) -> Dict[str, str]:
    run = {k: str(custom[k]) for k in RUN_KEYS if k in custom}
    # graph bags: the laws in use at the start, from the first diagnostics naming them
    for status in (st for msg in col.diagnostics for st in msg.status):
        if 'controller' in run and 'observer' in run:
            break
        values = {kv.key: kv.value for kv in status.values}
        name = status.name.rsplit(': ', 1)[-1]  # 'controller' or 'controller: controller'
        if name == 'controller' and 'law' in values:
            run.setdefault('controller', values['law'])
        elif name == 'observer' and status.message:
            run.setdefault('observer', status.message)
    return run


def analyze_bag(path: str | os.PathLike, start_s: float = 0.0,
                end_s: Optional[float] = None) -> BagReport:
    """
    Analyze a bag (see the module docstring).

    Parameters
    ----------
    path : path
        Bag directory (or one ``.mcap`` file).
    start_s, end_s : float
        The window (s from the first true-state stamp) of the tracking, estimation,
        effort and observer statistics; ``end_s`` None means the end of the bag.
        Timing, events and diagnostics always cover the whole bag.

    Raises
    ------
    BagError
        If the bag cannot be read, has no true state, or the window holds no sample.

    """
    col = _Collector()
    scan = scan_bag(path, col)
    notes: List[str] = []
    for f in scan.files:
        if f.stopped and not f.complete:
            notes.append(f'{f.path.name}: {f.stopped}; analyzed the {f.messages} messages '
                         f'before it' + (f' ({f.lost_bytes} bytes lost)' if f.lost_bytes
                                         else '') + '; auv bag reindex rebuilds its index')
    if scan.metadata_yaml is None and Path(path).is_dir():
        notes.append('no metadata.yaml (the recorder did not close the bag)')
    if col.undecodable:
        notes.append(f'{col.undecodable} messages could not be decoded and were skipped')
    if not col.truth:
        raise BagError(f'bag {path} has no {topic("truth").name} messages to analyze')
    ticks = sorted(col.truth)
    t0 = ticks[0]
    period_ns, missing = _grid(ticks)
    period_s = period_ns * 1e-9 if period_ns else 1.0 / LOOP_RATE_HZ
    span_s = (ticks[-1] - t0) * 1e-9
    lo = t0 + int(round(start_s * _NS))
    hi = ticks[-1] if end_s is None else t0 + int(round(end_s * _NS))
    window = [s for s in ticks if lo <= s <= hi]
    if not window:
        raise BagError(f'the window t = {start_s:g} .. {end_s if end_s is not None else span_s:g}'
                       f' s holds no true-state sample (the bag spans 0 .. {span_s:.3f} s)')
    window_s = ((window[0] - t0) * 1e-9, (window[-1] - t0) * 1e-9)
    duration = window_s[1] - window_s[0]
    truth_log: Dict[int, int] = {}
    for s, log in col.stamps['truth']:
        truth_log.setdefault(s, log)

    series: Dict[str, Dict[str, List[float]]] = {}
    tracking: List[AxisError] = []
    common = [s for s in window if s in col.reference]
    if common:
        tv = np.array([col.truth[s] for s in common])
        rv = np.array([col.reference[s] for s in common])
        for name, unit, ti, ri, angle in (('depth', 'm', 0, 0, False),
                                          ('yaw', 'deg', 2, 1, True),
                                          ('surge', 'm/s', 6, 2, False)):
            if name == 'depth' or _present(tv[:, ti], rv[:, ri]):
                e = tv[:, ti] - rv[:, ri]
                scale = math.degrees(1.0) if angle else 1.0
                if angle:
                    e = np.degrees(_wrap(e))
                tracking.append(error_stats(name, unit, e, period_s))
                series[f'{name} [{unit}]'] = {
                    't_s': [(s - t0) * 1e-9 for s in common],
                    'truth': (tv[:, ti] * scale).tolist(),
                    'reference': (rv[:, ri] * scale).tolist()}
    else:
        notes.append('no reference message shares a stamp with the true state in the window')

    estimation: List[AxisError] = []
    common = [s for s in window if s in col.estimate]
    if common:
        tv = np.array([col.truth[s] for s in common])
        ev = np.array([col.estimate[s] for s in common])
        for i, (name, unit, scale, angle) in enumerate(_STATE_AXES):
            if _present(tv[:, i], ev[:, i]):
                e = ev[:, i] - tv[:, i]
                e = _wrap(e) * scale if angle else e * scale
                estimation.append(error_stats(name, unit, e, period_s))
                panel = series.get(f'{name} [{unit}]')
                if panel is not None:
                    panel['t_estimate_s'] = [(s - t0) * 1e-9 for s in common]
                    panel['estimate'] = (ev[:, i] * scale).tolist()

    effort: List[EffortStat] = []
    labels = (('force x', 'N'), ('force y', 'N'), ('force z', 'N'), ('torque x', 'N m'),
              ('torque y', 'N m'), ('torque z', 'N m'))
    for source, names, scales in ((col.wrench, labels, (1.0,) * 6),
                                  (col.actuators, ((ACTUATOR_NAMES[0], 'deg'),
                                                   (ACTUATOR_NAMES[1], 'deg'),
                                                   (ACTUATOR_NAMES[2], 'N')),
                                   (math.degrees(1.0), math.degrees(1.0), 1.0))):
        keys = [s for s in sorted(source) if lo <= s <= hi]
        if not keys:
            continue
        arr = np.array([source[s] for s in keys])
        for i, (label, unit) in enumerate(names):
            if _present(arr[:, i]):
                effort.append(effort_stats(label, unit, arr[:, i] * scales[i], duration))
                series[f'{label} [{unit}]'] = {'t_s': [(s - t0) * 1e-9 for s in keys],
                                               'command': (arr[:, i] * scales[i]).tolist()}

    observer: Dict[str, float] = {}
    rows = [col.gain[s] for s in sorted(col.gain) if lo <= s <= hi]
    if rows:
        g = np.array(rows)
        observer = {'gain first 1/s': float(g[0, 0]), 'gain last 1/s': float(g[-1, 0]),
                    'gain min 1/s': float(np.min(g[:, 0])),
                    'gain max 1/s': float(np.max(g[:, 0])), 'B last': float(g[-1, 1]),
                    'innovation RMS m': float(np.sqrt(np.mean(g[:, 2] ** 2)))}

    events = [Event((stamp - t0) * 1e-9, st.name, st.message,
                    {kv.key: kv.value for kv in st.values})
              for stamp, msg in sorted(col.events, key=lambda e: e[0]) for st in msg.status]
    statuses: Dict[str, StatusSummary] = {}
    for msg in col.diagnostics:
        for st in msg.status:
            level = st.level[0] if isinstance(st.level, (bytes, bytearray)) else int(st.level)
            s = statuses.setdefault(st.name, StatusSummary(st.name, 0, 0, ''))
            s.reports += 1
            s.worst_level = max(s.worst_level, level)
            s.last_message = st.message
            s.last_values = {kv.key: kv.value for kv in st.values}
    custom = scan.custom_data()
    if not custom and col.run_info:
        from ..bag.reindex import run_info_custom_data
        custom = run_info_custom_data(col.run_info)
    return BagReport(str(path), scan.complete, notes, _run(custom, col), period_s,
                     len(ticks), missing, span_s, window_s, tracking, estimation, effort,
                     observer, _timing(col, truth_log, ticks), events,
                     list(statuses.values()), series)
