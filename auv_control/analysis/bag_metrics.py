r"""
What a run did: tracking, estimation, effort, saturation and timing (ROS-free).

:func:`analyze` computes the metrics of a :class:`~auv_control.analysis.run_data.RunData`
(from a bag, or collected in memory by ``auv campaign``); :func:`analyze_bag` reads a
bag written by the graph (``auv launch``) or by ``auv sim``, complete or not, and
analyzes it (``auv analyze``). Over a window of the run (seconds from the first
true-state stamp):

- **tracking**: truth minus reference of the same header stamp, per axis (depth m, yaw
  deg wrapped to (-180, 180], surge m/s): samples, RMSE, mean (bias), max \|e\|, final
  e, and IAE :math:`\sum_k |e_k| T` (unit s), :math:`T` the tick period;
- **estimation**: estimate minus truth of the same stamp, per state (depth, heave, yaw,
  yaw rate, pitch, pitch rate, surge), same statistics;
- **effort**: per command channel (wrench force and torque components in N and N m;
  fin angles in deg, propeller thrust in N): RMS, max \|u\|, the energy-like
  :math:`L_2 = \sum_k u_k^2 T` (unit² s) and the variation rate
  :math:`\sum_k |u_k - u_{k-1}| / t_\mathrm{window}` (unit/s), which chattering laws
  make large;
- **saturation**: the fraction of command samples with some channel at the plant's
  actuator limit (:data:`~auv_control.analysis.run_data.ACTUATOR_LIMITS`: Leonard's
  heave force and yaw torque, REMUS's fin angle and thrust; NaN for a model without
  limits);
- **observer**: gain in use (first, last, min, max, 1/s), dynamic gain B (last), RMS of
  the output innovation (m);
- **timing**, over the whole run, per loop topic: messages, ticks of the true-state grid
  it did not answer (no message with that stamp), duplicated stamps, the largest stamp
  gap (ms), the *age* (log time minus header stamp, ms: the recorder's clock against the
  stamping node's, so the sensor latency in ``auv sim`` bags and the transport delay as
  well in real-time graph bags) and the *delay after truth* (log time minus the log time
  of the true state of the same stamp, ms: both on the recorder's clock, so the
  sensing-estimation-control chain's latency without any clock offset);
- **events** (``/auv/events``) and the worst level and last message of every
  ``/diagnostics`` status.

An axis or channel is reported only when it is not identically zero in the window
(Leonard has no surge, the REMUS dive plane no yaw, the normal forms neither). The tick
period is the median true-state stamp step. :meth:`RunMetrics.flat` gives the numbers as
one flat mapping with unit-carrying keys (``depth.rmse_m``, ``yaw.rmse_deg``,
``effort.force_z.l2_n2s``, ``saturation.fraction``, ...): the ``metrics`` of
``auv analyze --json`` and the metric columns of ``auv campaign``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
import math
import os
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

from auv_msgs_py.topics import LOOP_RATE_HZ, topic
import numpy as np

from .run_data import COMMAND_CHANNELS, LOOP_KEYS, RunCollector, RunData
from ..bag.writer import BagError

_NS = 1_000_000_000
#: Unit -> key suffix of :meth:`RunMetrics.flat` (and of its square for L2).
UNIT_KEYS: Dict[str, Tuple[str, str]] = {
    'm': ('m', 'm2'), 'm/s': ('mps', 'm2ps2'), 'deg': ('deg', 'deg2'),
    'deg/s': ('degps', 'deg2ps2'), 'N': ('n', 'n2'), 'N m': ('nm', 'n2m2')}
#: Truth (and estimate) tuple fields compared in estimation: (axis, unit, scale, angle?)
STATE_AXES: Tuple[Tuple[str, str, float, bool], ...] = (
    ('depth', 'm', 1.0, False), ('heave', 'm/s', 1.0, False),
    ('yaw', 'deg', math.degrees(1.0), True), ('yaw rate', 'deg/s', math.degrees(1.0), False),
    ('pitch', 'deg', math.degrees(1.0), True),
    ('pitch rate', 'deg/s', math.degrees(1.0), False), ('surge', 'm/s', 1.0, False))
#: Tracked axes: (axis, unit, truth index, reference index, angle?)
TRACKED_AXES: Tuple[Tuple[str, str, int, int, bool], ...] = (
    ('depth', 'm', 0, 0, False), ('yaw', 'deg', 2, 1, True), ('surge', 'm/s', 6, 2, False))


@dataclass
class AxisError:
    """Statistics of an error signal over the window (in ``unit``; IAE in unit s)."""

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
    """Statistics of one command channel over the window (in ``unit``)."""

    channel: str
    unit: str
    samples: int
    rms: float
    max_abs: float
    l2: float
    variation_per_s: float
    limit: Optional[float] = None


@dataclass
class TopicTiming:
    """Timing of one loop topic over the whole run (ms)."""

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
    """One status of an ``/auv/events`` message (t from the first true-state stamp)."""

    t_s: float
    source: str
    message: str
    values: Dict[str, str] = field(default_factory=dict)


@dataclass
class StatusSummary:
    """One ``/diagnostics`` status name over the run."""

    name: str
    reports: int
    worst_level: int
    last_message: str
    last_values: Dict[str, str] = field(default_factory=dict)


@dataclass
class RunMetrics:
    """The analysis of one run (see the module docstring)."""

    run: Dict[str, str]
    notes: List[str]
    period_s: float
    ticks: int
    missing_ticks: int
    span_s: float
    window_s: Tuple[float, float]
    tracking: List[AxisError]
    estimation: List[AxisError]
    effort: List[EffortStat]
    saturation_fraction: float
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

    def flat(self) -> Dict[str, float]:
        """
        Return the numbers as one flat mapping with unit-carrying keys.

        ``<axis>.{rmse,mean,max_abs,final}_<u>`` and ``<axis>.iae_<u>s`` per tracked
        axis; the same prefixed ``estimate.`` per estimated state;
        ``effort.<channel>.{rms,max_abs}_<u>``, ``.l2_<u²>s`` and ``.variation_<u>ps``;
        ``saturation.fraction``; ``observer.*``; ``timing.missing_ticks``,
        ``timing.unanswered`` (most ticks a loop topic left unanswered),
        ``timing.delay_p95_ms`` and ``timing.delay_max_ms`` (worst topic); ``samples``.
        Spaces in names become ``_`` (``estimate.yaw_rate.rmse_degps``).
        """
        out: Dict[str, float] = {}
        for prefix, rows in (('', self.tracking), ('estimate.', self.estimation)):
            for a in rows:
                u = UNIT_KEYS[a.unit][0]
                k = prefix + a.axis.replace(' ', '_')
                out.update({f'{k}.rmse_{u}': a.rmse, f'{k}.mean_{u}': a.mean,
                            f'{k}.max_abs_{u}': a.max_abs, f'{k}.final_{u}': a.final,
                            f'{k}.iae_{u}s': a.iae})
        for e in self.effort:
            u, u2 = UNIT_KEYS[e.unit]
            k = f'effort.{e.channel}'
            out.update({f'{k}.rms_{u}': e.rms, f'{k}.max_abs_{u}': e.max_abs,
                        f'{k}.l2_{u2}s': e.l2, f'{k}.variation_{u}ps': e.variation_per_s})
        out['saturation.fraction'] = self.saturation_fraction
        names = {'gain first 1/s': 'gain_first_per_s', 'gain last 1/s': 'gain_last_per_s',
                 'gain min 1/s': 'gain_min_per_s', 'gain max 1/s': 'gain_max_per_s',
                 'B last': 'dynamic_gain_last', 'innovation RMS m': 'innovation_rms_m'}
        out.update({f'observer.{names[k]}': v for k, v in self.observer.items()})
        others = [t for t in self.timing if t.topic != 'truth']
        out['timing.missing_ticks'] = float(self.missing_ticks)
        out['timing.unanswered'] = float(max((t.missing for t in others), default=0))
        out['timing.delay_p95_ms'] = max((t.delay_p95_ms for t in others),
                                         default=float('nan'))
        out['timing.delay_max_ms'] = max((t.delay_max_ms for t in others),
                                         default=float('nan'))
        out['samples'] = float(self.tracking[0].samples if self.tracking else 0)
        return out

    def to_dict(self) -> Dict[str, Any]:
        """Return everything but the series as JSON-ready data (NaN becomes None)."""
        data = asdict(self)
        data.pop('series')
        data['metrics'] = self.flat()
        return _finite(data)


@dataclass
class BagAnalysis:
    """:func:`analyze_bag`'s result: the bag, whether it is complete, and its metrics."""

    path: str
    complete: bool
    metrics: RunMetrics

    def to_dict(self) -> Dict[str, Any]:
        """Return the analysis as JSON-ready data (``metrics`` is the flat mapping)."""
        return {'path': self.path, 'complete': self.complete, **self.metrics.to_dict()}


def _finite(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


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


def effort_stats(channel: str, unit: str, values: Sequence[float], period_s: float,
                 window_s: float, limit: Optional[float] = None) -> EffortStat:
    """
    Return the statistics of a command sequence.

    Parameters
    ----------
    channel, unit : str
        Labels.
    values : sequence of float
        The commands, in ``unit``, one per tick, in time order.
    period_s : float
        Tick period (s), for the L2 sum.
    window_s : float
        Window length (s), for the variation rate.
    limit : float, optional
        The actuator limit (``unit``), recorded with the statistics.

    """
    u = np.asarray(values, dtype=float)
    if not u.size:
        nan = float('nan')
        return EffortStat(channel, unit, 0, nan, nan, nan, nan, limit)
    var = float(np.sum(np.abs(np.diff(u)))) / window_s if window_s > 0 else float('nan')
    return EffortStat(channel, unit, int(u.size), float(np.sqrt(np.mean(u * u))),
                      float(np.max(np.abs(u))), float(np.sum(u * u) * period_s), var, limit)


def _pct(values: List[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float('nan')


def _grid(stamps: Sequence[int]) -> Tuple[int, int]:
    """Return (period ns, missing ticks) of a sorted, unique stamp sequence."""
    if len(stamps) < 2:
        return 0, 0
    d = np.diff(np.asarray(stamps, dtype=np.int64))
    period = int(np.median(d))
    missing = int(np.sum(np.maximum(np.rint(d / period).astype(np.int64) - 1, 0)))
    return period, missing


def _timing(data: RunData, ticks: Sequence[int]) -> List[TopicTiming]:
    truth_log: Dict[int, int] = {}
    for s, log in data.stamps['truth']:
        truth_log.setdefault(s, log)
    tick_set = set(ticks)
    out = []
    for key in LOOP_KEYS:
        pairs = data.stamps.get(key) or []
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


def _present(*columns: np.ndarray) -> bool:
    return any(bool(np.any(np.abs(c) > 1e-12)) for c in columns)


def analyze(data: RunData, start_s: float = 0.0, end_s: Optional[float] = None
            ) -> RunMetrics:
    """
    Compute the metrics of a run (see the module docstring).

    Parameters
    ----------
    data : RunData
        The run's signals.
    start_s, end_s : float
        The window (s from the first true-state stamp) of the tracking, estimation,
        effort, saturation and observer statistics; ``end_s`` None means the end of the
        run. Timing, events and diagnostics always cover the whole run.

    Raises
    ------
    ValueError
        If the run has no true state or the window holds no true-state sample.

    """
    notes = list(data.notes)
    if not data.truth:
        raise ValueError(f'no {topic("truth").name} messages to analyze')
    ticks = sorted(data.truth)
    t0 = ticks[0]
    period_ns, missing = _grid(ticks)
    period_s = period_ns * 1e-9 if period_ns else 1.0 / LOOP_RATE_HZ
    span_s = (ticks[-1] - t0) * 1e-9
    lo = t0 + int(round(start_s * _NS))
    hi = ticks[-1] if end_s is None else t0 + int(round(end_s * _NS))
    window = [s for s in ticks if lo <= s <= hi]
    if not window:
        raise ValueError(f'the window t = {start_s:g} .. '
                         f'{end_s if end_s is not None else span_s:g} s holds no true-state '
                         f'sample (the run spans 0 .. {span_s:.3f} s)')
    window_s = ((window[0] - t0) * 1e-9, (window[-1] - t0) * 1e-9)
    duration = window_s[1] - window_s[0]
    series: Dict[str, Dict[str, List[float]]] = {}

    tracking: List[AxisError] = []
    common = [s for s in window if s in data.reference]
    if common:
        tv = np.array([data.truth[s] for s in common])
        rv = np.array([data.reference[s] for s in common])
        for name, unit, ti, ri, angle in TRACKED_AXES:
            if name == 'depth' or _present(tv[:, ti], rv[:, ri]):
                scale = math.degrees(1.0) if angle else 1.0
                e = tv[:, ti] - rv[:, ri]
                e = _wrap(e) * scale if angle else e
                tracking.append(error_stats(name, unit, e, period_s))
                series[f'{name} [{unit}]'] = {
                    't_s': [(s - t0) * 1e-9 for s in common],
                    'truth': (tv[:, ti] * scale).tolist(),
                    'reference': (rv[:, ri] * scale).tolist()}
    else:
        notes.append('no reference shares a stamp with the true state in the window')

    estimation: List[AxisError] = []
    common = [s for s in window if s in data.estimate]
    if common:
        tv = np.array([data.truth[s] for s in common])
        ev = np.array([data.estimate[s] for s in common])
        for i, (name, unit, scale, angle) in enumerate(STATE_AXES):
            if _present(tv[:, i], ev[:, i]):
                e = ev[:, i] - tv[:, i]
                e = _wrap(e) * scale if angle else e * scale
                estimation.append(error_stats(name, unit, e, period_s))
                panel = series.get(f'{name} [{unit}]')
                if panel is not None:
                    panel['t_estimate_s'] = [(s - t0) * 1e-9 for s in common]
                    panel['estimate'] = (ev[:, i] * scale).tolist()

    effort: List[EffortStat] = []
    at_limit = commanded = 0
    for source_key in ('wrench', 'actuators'):
        source = getattr(data, source_key)
        keys = [s for s in sorted(source) if lo <= s <= hi]
        if not keys:
            continue
        arr = np.array([source[s] for s in keys])
        at = np.zeros(len(keys), dtype=bool)
        limited = False
        for name, unit, key, i, scale in COMMAND_CHANNELS:
            if key != source_key:
                continue
            u = arr[:, i] * scale
            limit = data.limits.get(name)
            if limit is not None:
                limited = True
                at |= np.abs(u) >= limit * (1.0 - 1e-9)
            if _present(u):
                effort.append(effort_stats(name, unit, u, period_s, duration, limit))
                series[f'{name} [{unit}]'] = {'t_s': [(s - t0) * 1e-9 for s in keys],
                                              'command': u.tolist()}
        if limited:
            at_limit += int(np.sum(at))
            commanded += len(keys)
    fraction = at_limit / commanded if commanded else float('nan')

    observer: Dict[str, float] = {}
    rows = [data.gain[s] for s in sorted(data.gain) if lo <= s <= hi]
    if rows:
        g = np.array(rows)
        observer = {'gain first 1/s': float(g[0, 0]), 'gain last 1/s': float(g[-1, 0]),
                    'gain min 1/s': float(np.min(g[:, 0])),
                    'gain max 1/s': float(np.max(g[:, 0])), 'B last': float(g[-1, 1]),
                    'innovation RMS m': float(np.sqrt(np.mean(g[:, 2] ** 2)))}

    events = [Event((stamp - t0) * 1e-9, source, message, values)
              for stamp, source, message, values in sorted(data.events, key=lambda e: e[0])]
    statuses: Dict[str, StatusSummary] = {}
    for name, level, message, values in data.statuses:
        s = statuses.setdefault(name, StatusSummary(name, 0, 0, ''))
        s.reports += 1
        s.worst_level = max(s.worst_level, level)
        s.last_message = message
        s.last_values = values
    return RunMetrics(dict(data.run), notes, period_s, len(ticks), missing, span_s,
                      window_s, tracking, estimation, effort, fraction, observer,
                      _timing(data, ticks), events, list(statuses.values()), series)


def analyze_bag(path: str | os.PathLike, start_s: float = 0.0,
                end_s: Optional[float] = None) -> BagAnalysis:
    """
    Read a bag (complete or not) and analyze it (see :func:`analyze`).

    A file that ends before its footer is analyzed up to its last readable chunk; the
    notes say so.

    Raises
    ------
    BagError
        If the bag cannot be read, has no true state, or the window holds no sample.

    """
    data, scan = RunCollector.from_bag(path)
    for f in scan.files:
        if not f.complete:
            data.notes.insert(0, f'{f.path.name}: {f.stopped}; analyzed the {f.messages} '
                                 'messages before it' + (f' ({f.lost_bytes} bytes lost)'
                                                         if f.lost_bytes else '')
                              + '; auv bag reindex rebuilds its index')
    if scan.metadata_yaml is None and Path(path).is_dir():
        data.notes.append('no metadata.yaml (the recorder did not close the bag)')
    try:
        metrics = analyze(data, start_s, end_s)
    except ValueError as exc:
        raise BagError(f'bag {path}: {exc}') from None
    return BagAnalysis(str(path), scan.complete, metrics)
