"""
Replaying a bag: paced playback of its messages, and laws run over its sensor stream.

ROS-free core of ``auv replay`` (the rclpy shell is :mod:`auv_control.cli.replay`):

* :func:`recorded` reads a bag's messages in log order, raw; :func:`play` hands them to a
  ``publish`` callable at their recorded spacing divided by ``rate``, paced on a
  monotonic clock, optionally after a clock callback (``/clock`` from the recorded times).
* :func:`replay_through` runs an observer and a control law open loop over the recorded
  sensor samples and reference, with the recorded command held as the observer's input
  (the command the vehicle really got), and compares the new commands with the recorded
  ones: per axis the RMS and largest difference and the correlation. Through the law and
  observer that recorded the bag, the commands are bit-identical.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field, fields as dataclass_fields
import math
import os
from pathlib import Path
import time
from typing import Any, Callable, Deque, Dict, Iterable, Iterator, List, Optional, Sequence, Tuple

import numpy as np


class ReplayError(ValueError):
    """A bag cannot be replayed as asked; the message says why (one line)."""


@dataclass(frozen=True)
class Recorded:
    """One recorded message: log time (ns), topic name, type, raw CDR payload."""

    log_ns: int
    topic: str
    msg_type: str
    data: bytes


@dataclass
class BagTopics:
    """The topics of a bag: ``{name: (type, count)}`` and the first/last log times (ns)."""

    topics: Dict[str, Tuple[str, int]]
    start_ns: int
    end_ns: int


def bag_topics(path: str | os.PathLike) -> BagTopics:
    """
    Return the topics of a bag and its time span.

    Raises
    ------
    ReplayError
        If the bag is missing or unreadable.

    """
    from rosbags.highlevel import AnyReader

    from .bag.writer import typestore

    path = Path(path)
    if not path.exists():
        raise ReplayError(f'bag not found: {path}')
    try:
        with AnyReader([path], default_typestore=typestore()) as reader:
            counts: Dict[str, Tuple[str, int]] = {}
            for c in reader.connections:
                old = counts.get(c.topic, (c.msgtype, 0))
                counts[c.topic] = (c.msgtype, old[1] + c.msgcount)
            return BagTopics(counts, int(reader.start_time), int(reader.end_time))
    except Exception as exc:  # noqa: B902 - rosbags raises several error types
        raise ReplayError(f'cannot read bag {path}: {exc}') from None


def recorded(path: str | os.PathLike, topics: Optional[Sequence[str]] = None,
             start_ns: Optional[int] = None) -> Iterator[Recorded]:
    """Yield the bag's messages (of ``topics``, from log time ``start_ns``) in log order."""
    from rosbags.highlevel import AnyReader

    from .bag.writer import typestore

    try:
        with AnyReader([Path(path)], default_typestore=typestore()) as reader:
            conns = [c for c in reader.connections if topics is None or c.topic in topics]
            for conn, log_ns, raw in reader.messages(connections=conns, start=start_ns):
                yield Recorded(int(log_ns), conn.topic, conn.msgtype, bytes(raw))
    except GeneratorExit:
        raise
    except Exception as exc:  # noqa: B902 - rosbags raises several error types
        raise ReplayError(f'cannot read bag {path}: {exc}') from None


# -- paced playback -----------------------------------------------------------------------

@dataclass
class PlayStats:
    """What a playback did: messages, clock messages, wall time, worst lateness (s)."""

    messages: int = 0
    clock_messages: int = 0
    wall_time_s: float = 0.0
    max_late_s: float = 0.0
    stopped: bool = False


def play(messages: Iterable[Recorded], publish: Callable[[Recorded], None],
         rate: float = 1.0, origin_ns: Optional[int] = None,
         clock: Optional[Callable[[int], None]] = None,
         should_stop: Callable[[], bool] = lambda: False,
         monotonic: Callable[[], float] = time.monotonic,
         sleep: Callable[[float], None] = time.sleep, max_sleep_s: float = 0.05) -> PlayStats:
    """
    Publish each message when its recorded offset from ``origin_ns``, over ``rate``, is due.

    Offsets are measured from ``origin_ns`` (default: the first message's log time) and
    waited for on ``monotonic``, from its value at the first message, so lateness does
    not accumulate. ``clock`` is called with a message's log time before the first
    message of each new log time (``/clock``). ``should_stop`` is polled at least every
    ``max_sleep_s`` of waiting.
    """
    if not (rate > 0 and math.isfinite(rate)):
        raise ReplayError(f'rate must be > 0, got {rate}')
    stats = PlayStats()
    t0 = monotonic()
    last_clock = None
    for msg in messages:
        if origin_ns is None:
            origin_ns = msg.log_ns
        if stats.messages == 0:  # from the first message on: opening the bag is not late
            t0 = monotonic()
        due = t0 + max(0, msg.log_ns - origin_ns) * 1e-9 / rate
        while True:
            if should_stop():
                stats.stopped = True
                stats.wall_time_s = monotonic() - t0
                return stats
            left = due - monotonic()
            if left <= 0:
                stats.max_late_s = max(stats.max_late_s, -left)
                break
            sleep(min(left, max_sleep_s))
        if clock is not None and msg.log_ns != last_clock:
            clock(msg.log_ns)
            last_clock = msg.log_ns
            stats.clock_messages += 1
        publish(msg)
        stats.messages += 1
    stats.wall_time_s = monotonic() - t0
    return stats


# -- a law over the recorded stream ---------------------------------------------------------

@dataclass
class AxisComparison:
    """One command axis: new against recorded over the stamps both have."""

    axis: str
    rms_diff: float
    max_diff: float
    correlation: float
    rms_recorded: float
    rms_new: float


@dataclass
class ThroughResult:
    """What :func:`replay_through` did and how its commands compare with the recorded."""

    controller: str
    observer: str
    recorded_controller: str
    recorded_observer: str
    command_topic: str
    recorded_commands: int
    new_commands: int
    matched: int
    identical: bool
    axes: List[AxisComparison] = field(default_factory=list)
    bag_path: Optional[str] = None
    messages: int = 0


def _rosbags_deserialize() -> Callable[[bytes, str], Any]:
    from .bag.writer import typestore
    store = typestore()
    return lambda raw, msgtype: store.deserialize_cdr(raw, msgtype)


class _Through:
    """
    An observer and a controller fed from a recording, in the recording's order.

    The recorded sensor samples, reference and command go to the stages at their place
    in the bag. The new observer's outputs reach the controller where the recorded ones
    of the same stamp are in the bag (so the order of the original run is kept), or at
    once when the recording has none or is already past that stamp.
    """

    DERIVED = ('estimate', 'observer_gain')

    def __init__(self, params: Dict[str, Dict[str, Any]], recorded_keys: Iterable[str]) -> None:
        from .stages import ControllerStage, ObserverStage

        self.observer = ObserverStage(params['observer'])
        self.controller = ControllerStage(params['controller'])
        self.command_key = ('actuators' if self.controller.spec.command == 'actuators'
                            else 'wrench')
        keys = set(recorded_keys)
        self.hold = {k: k in keys for k in self.DERIVED}
        self.pending: Dict[str, Dict[int, Any]] = {k: {} for k in self.DERIVED}
        self.passed: Dict[str, int] = {k: -1 for k in self.DERIVED}
        self.inputs: Dict[str, List[Callable[[Any], list]]] = {
            'pressure': [self.observer.on_pressure], 'imu': [self.observer.on_imu],
            'velocity': [self.observer.on_velocity],
            'reference': [self.observer.on_reference, self.controller.on_reference],
            'wrench': [self.observer.on_wrench]}
        self.to_controller = {'estimate': self.controller.on_estimate,
                              'observer_gain': self.controller.on_gain}

    def feed(self, key: str, msg: Any) -> List[Tuple[str, Any]]:
        """Deliver one recorded message; return the new messages ``(key, msg)`` it caused."""
        out: List[Tuple[str, Any]] = []
        if key in self.DERIVED:
            from auv_msgs_py import convert
            stamp = convert.ns_from_time(msg.header.stamp)
            self.passed[key] = max(self.passed[key], stamp)
            for s in sorted(s for s in self.pending[key] if s <= stamp):
                out.extend(self._route(key, self.pending[key].pop(s)))
            return out
        queue: Deque[Tuple[str, Any]] = deque()
        for handler in self.inputs.get(key, ()):
            queue.extend(handler(msg))
        while queue:
            k, m = queue.popleft()
            if k in self.DERIVED:
                from auv_msgs_py import convert
                stamp = convert.ns_from_time(m.header.stamp)
                if self.hold[k] and stamp > self.passed[k]:
                    self.pending[k][stamp] = m
                    out.append((k, m))
                    continue
                out.append((k, m))
                queue.extend(self.to_controller[k](m))
            else:
                out.append((k, m))
        return out

    def _route(self, key: str, msg: Any) -> List[Tuple[str, Any]]:
        out: List[Tuple[str, Any]] = []
        queue: Deque[Tuple[str, Any]] = deque(self.to_controller[key](msg))
        while queue:
            k, m = queue.popleft()
            out.append((k, m))
        return out

    def flush(self) -> List[Tuple[str, Any]]:
        """Deliver what is still held (the recording ended); return the new messages."""
        out: List[Tuple[str, Any]] = []
        for key in self.DERIVED:
            for s in sorted(self.pending[key]):
                out.extend(self._route(key, self.pending[key].pop(s)))
        return out


def _command_values(key: str, msg: Any) -> Tuple[int, Tuple[float, ...], Tuple[str, ...]]:
    from auv_msgs_py import convert
    stamp, cmd = (convert.actuators_from_joint_state(msg) if key == 'actuators'
                  else convert.command_from_wrench(msg))
    names = tuple(f.name for f in dataclass_fields(cmd))
    return stamp, tuple(float(getattr(cmd, n)) for n in names), names


def compare_commands(recorded_cmds: Dict[int, Tuple[float, ...]],
                     new_cmds: Dict[int, Tuple[float, ...]], names: Sequence[str]
                     ) -> Tuple[int, List[AxisComparison]]:
    """Return (stamps compared, per-axis comparison) over the stamps both have."""
    stamps = sorted(set(recorded_cmds) & set(new_cmds))
    if not stamps:
        return 0, []
    a = np.array([recorded_cmds[s] for s in stamps], dtype=float)
    b = np.array([new_cmds[s] for s in stamps], dtype=float)
    out = []
    for i, name in enumerate(names):
        d = b[:, i] - a[:, i]
        sa, sb = float(a[:, i].std()), float(b[:, i].std())
        corr = (float(np.corrcoef(a[:, i], b[:, i])[0, 1]) if sa > 0 and sb > 0
                else float('nan'))
        out.append(AxisComparison(name, float(np.sqrt(np.mean(d * d))),
                                  float(np.max(np.abs(d))), corr,
                                  float(np.sqrt(np.mean(a[:, i] ** 2))),
                                  float(np.sqrt(np.mean(b[:, i] ** 2)))))
    return len(stamps), out


def replay_through(path: str | os.PathLike, controller: str, observer: Optional[str] = None,
                   deserialize: Optional[Callable[[bytes, str], Any]] = None,
                   serialize: Optional[Callable[[Any], bytes]] = None,
                   out_bag: Optional[str | os.PathLike] = None,
                   progress: Optional[Callable[[int, int], None]] = None) -> ThroughResult:
    """
    Run ``controller`` (and ``observer``, default the bag's) over a bag's sensor stream.

    Every other parameter is the bag's (its run metadata). Writes ``out_bag`` when given
    (needs ``serialize``): the recording with the estimate, observer gain and command
    replaced by the new ones, at the log times of the recorded messages that caused them.

    Raises
    ------
    ReplayError
        If the bag has no run metadata, or no command topic of the law's kind.

    """
    from auv_msgs_py.topics import topic, topic_by_name

    from .bag.writer import BagWriter
    from .campaign import read_run_info, RerunError
    from .runner import run_metadata

    try:
        info = read_run_info(path)
    except RerunError as exc:
        raise ReplayError(str(exc).replace('auv rerun needs', 'auv replay --through needs')
                          ) from None
    params = {k: dict(v) for k, v in info.params.items()}
    rec_law = str(params['controller'].get('controller', ''))
    rec_obs = str(params['observer'].get('observer', ''))
    params['controller']['controller'] = controller
    params['observer']['observer'] = observer or rec_obs
    span = bag_topics(path)
    keys = {}
    for name in span.topics:
        try:
            keys[name] = topic_by_name(name).key
        except KeyError:
            continue
    through = _Through(params, keys.values())
    cmd_key = through.command_key
    cmd_name = topic(cmd_key).name
    if cmd_name not in span.topics:
        raise ReplayError(f'bag {path} has no recorded {cmd_key} command ({cmd_name}) to '
                          f'compare law {controller!r} with')
    deserialize = deserialize or _rosbags_deserialize()
    replaced = {topic(k).name for k in ('estimate', 'observer_gain', cmd_key)}
    bag = None
    if out_bag is not None:
        if serialize is None:
            raise ValueError('writing a bag needs a serialize function')
        meta = run_metadata(params, 'replay')
        meta.update({'replay.source': str(path), 'replay.through':
                     f'{controller},{params["observer"]["observer"]}'})
        bag = BagWriter(out_bag, custom_data=meta)
        for name, (msgtype, _) in span.topics.items():
            if name in keys:
                spec = topic(keys[name])
                bag.add_topic(name, msgtype, spec.qos.reliability, spec.qos.durability,
                              spec.qos.depth)
            else:
                bag.add_topic(name, msgtype)
        for k in ('estimate', 'observer_gain', cmd_key, 'events'):
            spec = topic(k)
            bag.add_topic(spec.name, spec.msg_type, spec.qos.reliability,
                          spec.qos.durability, spec.qos.depth)
    total = sum(c for _, c in span.topics.values())
    rec_cmds: Dict[int, Tuple[float, ...]] = {}
    new_cmds: Dict[int, Tuple[float, ...]] = {}
    names: Tuple[str, ...] = ()
    n = 0

    def emit(outputs: List[Tuple[str, Any]], log_ns: int) -> None:
        nonlocal names
        for k, m in outputs:
            if k == cmd_key:
                stamp, values, names = _command_values(k, m)
                new_cmds[stamp] = values
            if bag is not None and k in ('estimate', 'observer_gain', cmd_key, 'events'):
                bag.write(topic(k).name, log_ns, serialize(m))  # type: ignore[misc]

    wanted = set(keys) - {topic('diagnostics').name, topic('run_info').name}
    last_log = span.start_ns
    try:
        for rec in recorded(path):
            n += 1
            last_log = rec.log_ns
            if bag is not None and rec.topic not in replaced:
                bag.write(rec.topic, rec.log_ns, rec.data)
            if rec.topic in wanted:
                key = keys[rec.topic]
                msg = deserialize(rec.data, rec.msg_type)
                if key == cmd_key:
                    stamp, values, names = _command_values(key, msg)
                    rec_cmds[stamp] = values
                if key in through.inputs or key in through.DERIVED:
                    emit(through.feed(key, msg), rec.log_ns)
            if progress is not None and n % 2000 == 0:
                progress(n, total)
        emit(through.flush(), last_log)
    finally:
        if bag is not None:
            bag.close()
    if progress is not None:
        progress(total, total)
    matched, axes = compare_commands(rec_cmds, new_cmds, names)
    identical = (matched == len(rec_cmds) == len(new_cmds) > 0
                 and all(rec_cmds[s] == new_cmds[s] for s in rec_cmds))
    return ThroughResult(controller, params['observer']['observer'], rec_law, rec_obs,
                         cmd_name, len(rec_cmds), len(new_cmds), matched, identical, axes,
                         str(bag.path) if bag is not None else None, n)
