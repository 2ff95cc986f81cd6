"""
The message-in / message-out logic of a node, without rclpy.

A :class:`Stage` is what a node *does*: it is built from resolved parameter values,
consumes messages of the topic keys in :attr:`Stage.INPUTS` and returns the messages it
publishes as ``(topic_key, message)`` pairs. The rclpy node (:mod:`auv_msgs_py.ros_node`)
only wires subscriptions, publishers and parameters to a stage; the headless runner calls
the same stages in the same data-driven order. Graph and headless runs therefore produce
the same payloads from the same code.

Reliability is part of the stage, so every run path has it: each input message is
validated (:class:`~auv_msgs_py.validate.InputGuard`, through :meth:`Stage.accept`)
before the core sees it; time-driven behaviour (the watchdogs of the observer and the
controller) runs in :meth:`Stage.on_time`, which the node calls from a timer on its
clock (the headless runner does not call it: on simulated time the data are always on
time); :class:`Health` holds the active conditions (WARN/ERROR) whose changes become
events on the ``events`` topic; :class:`LoopStats` measures the loop rate and jitter
from the stamps of the steps. See ``docs/safety.md``.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar, Dict, List, Mapping, Optional, Tuple

from . import convert
from .params import ParamSpec, resolve
from .validate import InputGuard

Output = Tuple[str, Any]

#: The validation parameter every stage declares (see docs/safety.md).
VALIDATION_PARAMS: Tuple[ParamSpec, ...] = (
    ParamSpec('validation.max_future_s', 1.0, 'reject an input whose stamp is more than this '
              'after the node clock (lockstep: keep above lockstep.clock_period_ticks '
              'periods) [s]', 0.0, 1e6),
)


class Health:
    """
    The active health conditions of a stage and the events their changes make.

    A condition (``'failsafe'``, ``'stale'``, ``'input'``...) is raised with a level
    (WARN or ERROR) and a message, and cleared when it is over; each raise, change and
    clear appends a ``DiagnosticStatus`` event named ``'<node>: <condition>'`` to
    ``events`` (the stage's pending events, published with its next output). The
    stage's level is the highest active one (OK when none).
    """

    def __init__(self, node: str, events: List[Any]) -> None:
        self.node = node
        self.events = events
        self.active: Dict[str, Tuple[int, str]] = {}
        self.raised = 0

    @property
    def level(self) -> int:
        """Return the highest active level; OK when none is active."""
        return max((lv for lv, _ in self.active.values()), default=convert.OK)

    @property
    def message(self) -> str:
        """Return the messages of the conditions at the highest level ('' when none)."""
        level = self.level
        return '; '.join(m for lv, m in self.active.values() if lv == level)

    def raise_(self, name: str, level: int, message: str, **values: Any) -> None:
        """Set condition ``name`` active; an event if it is new or its level changed."""
        old = self.active.get(name)
        self.active[name] = (level, message)
        if old is None or old[0] != level:
            self.raised += 1
            self.events.append(convert.diagnostic_status(
                f'{self.node}: {name}', level, message, values=values))

    def clear(self, name: str, message: str, **values: Any) -> None:
        """Clear condition ``name`` if active, with an OK event."""
        if self.active.pop(name, None) is not None:
            self.events.append(convert.diagnostic_status(
                f'{self.node}: {name}', convert.OK, message, values=values))


class LoopStats:
    """
    Rate and jitter of a loop from the stamps of its steps, since the last snapshot.

    Jitter is the standard deviation of the interval between consecutive steps; the
    largest interval is reported too (a gap shows there). A few float operations per step.
    """

    def __init__(self) -> None:
        self.last_ns = -1
        self.n = 0
        self.sum_s = self.sum2_s2 = self.max_s = 0.0

    def add(self, stamp_ns: int) -> None:
        """Record one step at ``stamp_ns``."""
        last = self.last_ns
        if stamp_ns > last:
            if last >= 0:
                dt = (stamp_ns - last) * 1e-9
                self.n += 1
                self.sum_s += dt
                self.sum2_s2 += dt * dt
                if dt > self.max_s:
                    self.max_s = dt
            self.last_ns = stamp_ns

    def snapshot(self) -> Dict[str, str]:
        """Return ``loop_rate_hz``, ``loop_jitter_ms``, ``loop_max_interval_ms``; restart."""
        n = self.n
        if n == 0:
            values = {'loop_rate_hz': 'nan', 'loop_jitter_ms': 'nan',
                      'loop_max_interval_ms': 'nan'}
        else:
            mean = self.sum_s / n
            var = max(0.0, self.sum2_s2 / n - mean * mean)
            values = {'loop_rate_hz': f'{1.0 / mean:.3f}' if mean > 0 else 'inf',
                      'loop_jitter_ms': f'{1e3 * math.sqrt(var):.3f}',
                      'loop_max_interval_ms': f'{1e3 * self.max_s:.3f}'}
        self.n = 0
        self.sum_s = self.sum2_s2 = self.max_s = 0.0
        return values


class Stage:
    """Base class of node logic (see module docstring)."""

    #: Node name (also the name of its block in a parameter file).
    NODE: ClassVar[str] = ''
    #: Declared parameters.
    SPECS: ClassVar[Tuple[ParamSpec, ...]] = ()
    #: ``{topic_key: method_name}`` of the inputs.
    INPUTS: ClassVar[Dict[str, str]] = {}
    #: Topic keys of the outputs.
    OUTPUTS: ClassVar[Tuple[str, ...]] = ()

    def __init__(self, values: Mapping[str, Any] | None = None) -> None:
        self.params: Dict[str, Any] = resolve(self.SPECS, values or {}, self.NODE)
        self.events: List[Any] = []
        self.health = Health(self.NODE, self.events)
        self.guard = InputGuard(tuple(self.INPUTS))
        self.loop = LoopStats()
        self._rejected_seen = 0
        self.configure()
        self._configure_guard()

    def _configure_guard(self) -> None:
        if 'validation.max_future_s' in self.params:
            self.guard.max_future_ns = int(round(self.params['validation.max_future_s'] * 1e9))

    def accept(self, key: str, msg: Any) -> int:
        """
        Validate one input message; return its stamp (ns), or -1 if it is rejected.

        Every ``on_*`` input method calls this first and returns nothing for a rejected
        message, which therefore never reaches the core. The first rejection after a
        quiet diagnostics period raises the WARN condition ``input``.
        """
        stamp = self.guard.check(key, msg)
        if stamp < 0 and 'input' not in self.health.active:
            self.health.raise_('input', convert.WARN,
                               f'rejecting input messages ({self.guard.last_reason})')
        return stamp

    def on_time(self, now_ns: int) -> List[Output]:
        """
        Advance the stage's clock to ``now_ns`` (ns); return what it publishes then.

        The node calls it from a timer on its clock at the loop rate. It sets the
        reference of the future-stamp check (a clock of 0, ROS time before the first
        ``/clock``, counts as unknown) and runs :meth:`watch`, which the stages with a
        watchdog override; pending events are published with the clock's stamp.
        """
        if now_ns > 0:
            self.guard.clock_ns = now_ns
        out = self.watch(now_ns)
        return out + self.flush_events(now_ns)

    def watch(self, now_ns: int) -> List[Output]:
        """Time-driven checks (watchdog); the default has none."""
        return []

    def flush_events(self, stamp_ns: int) -> List[Output]:
        """Return the pending events as one ``events`` output stamped ``stamp_ns``."""
        if not self.events or 'events' not in self.OUTPUTS or stamp_ns < 0:
            return []
        msg = convert.diagnostic_array(stamp_ns, self.events)
        self.events.clear()
        return [('events', msg)]

    def health_values(self, now_ns: int) -> Dict[str, Any]:
        """
        Return the common diagnostic values and end the period of the ``input`` condition.

        Values: ``loop_rate_hz``, ``loop_jitter_ms``, ``loop_max_interval_ms`` (since the
        last call), ``age_s.<input>`` (``now_ns`` minus the last accepted stamp),
        ``rejected.<input>``, ``rejected.<kind>`` and ``last_rejection``. The ``input``
        condition is cleared when no message was rejected since the previous call.
        """
        values: Dict[str, Any] = dict(self.loop.snapshot())
        g = self.guard
        for key in g.keys:
            last = g.last_seen_ns[key]
            values[f'age_s.{key}'] = f'{(now_ns - last) * 1e-9:.3f}' if last >= 0 else 'nan'
        values.update({f'rejected.{k}': v for k, v in g.rejected.items()})
        values.update({f'rejected.{k}': v for k, v in g.by_kind.items() if v})
        if g.last_reason:
            values['last_rejection'] = g.last_reason
        if g.total_rejected == self._rejected_seen:
            self.health.clear('input', 'inputs valid again')
        self._rejected_seen = g.total_rejected
        return values

    def status(self, name: str, ok_message: str, now_ns: int,
               values: Optional[Dict[str, Any]] = None) -> Any:
        """Return the stage's ``DiagnosticStatus``: health level and message, all values."""
        all_values = dict(values or {})
        all_values.update(self.health_values(now_ns))
        level = self.health.level
        message = self.health.message if level != convert.OK else ok_message
        return convert.diagnostic_status(name, level, message, values=all_values)

    def configure(self) -> None:
        """Build the core objects from :attr:`params` (called at start and on changes)."""

    def set_params(self, changed: Mapping[str, Any]) -> None:
        """Apply validated parameter changes; takes effect at the next step."""
        self.params.update(changed)
        self.apply_params(changed)
        self._configure_guard()

    def apply_params(self, changed: Mapping[str, Any]) -> None:
        """Rebuild what ``changed`` affects; the default rebuilds everything but state."""
        self.configure()

    def check_params(self, changed: Mapping[str, Any]) -> str | None:
        """Return a reason to reject a consistent set of changes, or None (cross-checks)."""
        return None

    def diagnostics(self, stamp_ns: int) -> List[Any]:
        """Return ``diagnostic_msgs/DiagnosticStatus`` entries describing the stage."""
        return []


class StampJoin:
    """
    Pair the latest messages of several inputs by header stamp, tolerant of reordering.

    Each input keeps its last ``depth`` samples by stamp. :meth:`add` returns the
    complete sets (one sample per input, all with the same stamp) that became available,
    oldest first, and never a stamp at or before the last one returned, so each sample
    is answered once and a late sample never makes the output go back in time.
    """

    def __init__(self, inputs: Tuple[str, ...], depth: int = 8) -> None:
        self.inputs = inputs
        self.depth = depth
        self.buffers: Dict[str, Dict[int, Any]] = {k: {} for k in inputs}
        self.last_stamp_ns = -1
        self.dropped = 0

    def add(self, key: str, stamp_ns: int, value: Any) -> List[Tuple[int, Dict[str, Any]]]:
        """Store one sample; return the newly complete ``(stamp, {input: value})`` sets."""
        if stamp_ns <= self.last_stamp_ns:
            self.dropped += 1
            return []
        buf = self.buffers[key]
        buf[stamp_ns] = value
        if len(buf) > self.depth:
            del buf[min(buf)]
            self.dropped += 1
        ready = sorted(set.intersection(*(set(b) for b in self.buffers.values())))
        out = []
        for stamp in ready:
            out.append((stamp, {k: self.buffers[k][stamp] for k in self.inputs}))
            self.last_stamp_ns = stamp
        if ready:
            for b in self.buffers.values():
                stale = [s for s in b if s <= self.last_stamp_ns]
                self.dropped += sum(1 for s in stale if s not in ready)  # never paired
                for s in stale:
                    del b[s]
        return out
