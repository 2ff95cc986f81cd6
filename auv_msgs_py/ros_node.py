"""
The thin rclpy shell shared by every node: a :class:`Stage` wired to ROS.

:class:`StageNode` declares the stage's parameters with descriptors (description with
units, ranges, read-only), validates every change in the on-set callback (a rejected
value returns the reason and changes nothing), applies accepted changes in the post-set
callback, creates the publishers and subscriptions of the stage's topic keys from the
topic table, and publishes ``/diagnostics`` once a second. A second timer on the node
clock (ROS time: simulated time under ``use_sim_time``) calls :meth:`Stage.on_time` at
the loop rate (``watchdog.period_s``), which runs the watchdogs; rejected input messages
are logged at most once per :data:`REJECT_LOG_PERIOD_S`, and every event the stage
publishes (failsafe, recovery, health changes) is logged at its level.
:func:`run_node` is the
``main()`` of every executable: it accepts ``--ros-args``, turns configuration errors
into one line and a non-zero exit, and treats Ctrl-C/SIGTERM as a normal end.
"""

from __future__ import annotations

import importlib
import signal
import sys
import time
from typing import Any, Callable, Dict, List, Optional, Sequence, Type

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
import rclpy
from rclpy.exceptions import (InvalidParameterTypeException, InvalidParameterValueException,
                              ParameterException)
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter

from . import convert
from .params import check_value, ParameterError, ParamSpec
from .ros_qos import topic_qos
from .stage import Output, Stage
from .topics import LOOP_PERIOD_S, topic

#: Rejected input messages are logged at most once per this many seconds (wall time).
REJECT_LOG_PERIOD_S = 5.0

_TYPES = {bool: Parameter.Type.BOOL, int: Parameter.Type.INTEGER,
          float: Parameter.Type.DOUBLE, str: Parameter.Type.STRING}


def message_class(msg_type: str) -> type:
    """Return the Python class of ``pkg/msg/Type``."""
    pkg, _, name = msg_type.split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """Return the rclpy ``ParameterDescriptor`` of a spec."""
    # dynamic_typing: the type is checked by check_value in the on-set callback, whose
    # reason names the parameter and accepts an integer for a double (then coerced).
    desc = ParameterDescriptor(name=spec.name, type=_TYPES[type(spec.default)].value,
                               description=spec.description, read_only=spec.read_only,
                               dynamic_typing=True)
    if spec.choices:
        desc.additional_constraints = 'one of: ' + ', '.join(spec.choices)
    has_range = spec.min_value is not None or spec.max_value is not None
    if isinstance(spec.default, float) and has_range:
        desc.floating_point_range = [FloatingPointRange(
            from_value=float(spec.min_value if spec.min_value is not None else -1e308),
            to_value=float(spec.max_value if spec.max_value is not None else 1e308), step=0.0)]
    elif isinstance(spec.default, int) and not isinstance(spec.default, bool) and has_range:
        desc.integer_range = [IntegerRange(
            from_value=int(spec.min_value if spec.min_value is not None else -2 ** 63),
            to_value=int(spec.max_value if spec.max_value is not None else 2 ** 63 - 1), step=1)]
    return desc


class SpecNode(Node):
    """A node whose parameters come from a tuple of :class:`ParamSpec`."""

    def __init__(self, name: str, specs: Sequence[ParamSpec], **kwargs: Any) -> None:
        super().__init__(name, **kwargs)
        self._specs = {s.name: s for s in specs}
        values: Dict[str, Any] = {}
        for spec in specs:
            try:
                param = self.declare_parameter(spec.name, spec.default, descriptor(spec))
            except (InvalidParameterTypeException, InvalidParameterValueException,
                    ParameterException) as exc:
                raise ParameterError(f'{name}: parameter {spec.name!r}: {exc} (allowed: '
                                     f'{spec.type_name} {spec.range_text()})') from None
            value = param.value
            reason = check_value(spec, value)
            if reason:
                raise ParameterError(f'{name}: {reason}')
            values[spec.name] = float(value) if isinstance(spec.default, float) else value
        self.param_values = values
        self.add_on_set_parameters_callback(self._on_set)
        self.add_post_set_parameters_callback(self._post_set)

    def _on_set(self, params: List[Parameter]) -> SetParametersResult:
        changed: Dict[str, Any] = {}
        for p in params:
            spec = self._specs.get(p.name)
            if spec is None:
                return SetParametersResult(successful=False,
                                           reason=f'unknown parameter {p.name!r}')
            reason = check_value(spec, p.value)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
            changed[p.name] = p.value
        reason = self.check_changes(changed)
        if reason:
            return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _post_set(self, params: List[Parameter]) -> None:
        changed = {p.name: (float(p.value) if isinstance(self._specs[p.name].default, float)
                            else p.value) for p in params if p.name in self._specs}
        self.param_values.update(changed)
        self.apply_changes(changed)
        for name, value in changed.items():
            self.get_logger().info(f'parameter {name} set to {value!r}')

    def check_changes(self, changed: Dict[str, Any]) -> Optional[str]:
        """Cross-parameter validation hook; return a reason to reject."""
        return None

    def apply_changes(self, changed: Dict[str, Any]) -> None:
        """Apply accepted changes (hook)."""


class StageNode(SpecNode):
    """A :class:`Stage` wired to ROS topics (see module docstring)."""

    def __init__(self, stage_cls: Type[Stage], **kwargs: Any) -> None:
        super().__init__(stage_cls.NODE, stage_cls.SPECS, **kwargs)
        self.stage = stage_cls(self.param_values)
        self.pubs = {key: self.create_publisher(message_class(topic(key).msg_type),
                                                topic(key).name, topic_qos(key))
                     for key in stage_cls.OUTPUTS}
        self.received: Dict[str, int] = dict.fromkeys(stage_cls.INPUTS, 0)
        for key, method in stage_cls.INPUTS.items():
            self.create_subscription(message_class(topic(key).msg_type), topic(key).name,
                                     self._callback(key, getattr(self.stage, method)),
                                     topic_qos(key))
        self._diag_pub = self.create_publisher(message_class(topic('diagnostics').msg_type),
                                               topic('diagnostics').name,
                                               topic_qos('diagnostics'))
        self.create_timer(1.0, self._publish_diagnostics)
        self._rejects_logged = 0
        self._reject_log_wall = -REJECT_LOG_PERIOD_S
        self.create_timer(float(self.param_values.get('watchdog.period_s', LOOP_PERIOD_S)),
                          self._on_time)

    def _callback(self, key: str, method: Callable[[Any], List[Output]]) -> Callable:
        guard = self.stage.guard

        def callback(msg: Any) -> None:
            self.received[key] += 1
            now = self.now_ns()
            if now > 0:  # the arrival time (input ages) and the future-stamp reference
                guard.clock_ns = now
            self.publish(method(msg))
            if guard.total_rejected != self._rejects_logged:
                self._log_rejections()
        return callback

    def _on_time(self) -> None:
        """Timer at the loop rate: the stage's time-driven checks (watchdog)."""
        self.publish(self.stage.on_time(self.now_ns()))
        if self.stage.guard.total_rejected != self._rejects_logged:
            self._log_rejections()

    def _log_rejections(self) -> None:
        """Log rejected input messages, at most once per REJECT_LOG_PERIOD_S."""
        wall = time.monotonic()
        if wall - self._reject_log_wall < REJECT_LOG_PERIOD_S:
            return
        guard = self.stage.guard
        new = guard.total_rejected - self._rejects_logged
        self._rejects_logged = guard.total_rejected
        self._reject_log_wall = wall
        self.get_logger().warning(f'rejected {new} input message(s) (total '
                                  f'{guard.total_rejected}); last: {guard.last_reason}')

    def publish(self, outputs: List[Output]) -> None:
        """Publish the stage's outputs on their topics (events are logged too)."""
        for key, msg in outputs:
            self.pubs[key].publish(msg)
            if key == 'events':
                self._log_events(msg)

    def _log_events(self, msg: Any) -> None:
        logger = self.get_logger()
        for status in msg.status:
            level = convert.status_level(status)
            text = f'{status.name}: {status.message}'
            if level >= convert.ERROR:
                logger.error(text)
            elif level == convert.WARN:
                logger.warning(text)
            else:
                logger.info(text)

    def check_changes(self, changed: Dict[str, Any]) -> Optional[str]:
        """Delegate cross-checks to the stage."""
        return self.stage.check_params(changed)

    def apply_changes(self, changed: Dict[str, Any]) -> None:
        """Hand accepted changes to the stage (effective at its next step)."""
        self.stage.set_params(changed)

    def now_ns(self) -> int:
        """Return the node clock's time in nanoseconds (sim time if use_sim_time)."""
        return self.get_clock().now().nanoseconds

    def _publish_diagnostics(self) -> None:
        stamp = self.now_ns()
        statuses = self.stage.diagnostics(stamp)
        for status in statuses:
            status.name = f'{self.get_name()}: {status.name}'
            status.values.extend(convert.diagnostic_status(
                '', 0, '', values={f'received.{k}': v for k, v in self.received.items()}).values)
        self._diag_pub.publish(convert.diagnostic_array(stamp, statuses))


def run_node(factory: Callable[[], Node], args: Optional[List[str]] = None) -> int:
    """
    Run one node until Ctrl-C, SIGTERM or external shutdown; return the exit status.

    Configuration errors (:class:`ParameterError`, bad files) print one line to stderr
    and return 2; they never show a traceback.
    """
    args = sys.argv if args is None else args
    reason = check_params_files(args)
    if reason:  # rcl would log its own multi-line error first
        print(f'error: {reason}', file=sys.stderr)
        return 2
    try:
        rclpy.init(args=args)
    except Exception as exc:  # rclpy raises RCLError for bad --ros-args or param files
        print(f'error: cannot start node: {_one_line(exc)}', file=sys.stderr)
        return 2
    node: Optional[Node] = None
    previous = signal.signal(signal.SIGTERM, lambda *_: rclpy.try_shutdown())
    try:
        try:
            node = factory()
        except (ParameterError, ValueError, OSError) as exc:
            # configuration errors (bad parameters, files, directories) found while the
            # node is built: one line, no traceback; errors while spinning are bugs and
            # keep their traceback
            print(f'error: {exc}', file=sys.stderr)
            return 2
        spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)
        if node is not None:
            close = getattr(node, 'close', None)
            if callable(close):
                close()
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


def check_params_files(args: Sequence[str]) -> Optional[str]:
    """
    Return why a ``--params-file`` of the ROS arguments cannot be used, or None.

    Checked before ``rclpy.init`` so that a missing, unreadable or non-YAML file ends with
    one line (rcl logs a line of its own and then raises a message with parser
    internals).
    """
    import yaml

    from .params import yaml_loader

    in_ros_args = False
    for i, arg in enumerate(args):
        if arg == '--ros-args':
            in_ros_args = True
        elif arg == '--':
            in_ros_args = False
        elif in_ros_args and arg == '--params-file':
            if i + 1 >= len(args):
                return '--params-file needs a file name'
            path = args[i + 1]
            try:
                with open(path, encoding='utf-8') as fh:
                    yaml.load(fh, Loader=yaml_loader())
            except FileNotFoundError:
                return f'parameter file not found: {path}'
            except IsADirectoryError:
                return f'parameter file is a directory: {path}'
            except OSError as exc:
                return f'cannot read parameter file {path}: {exc.strerror}'
            except yaml.YAMLError as exc:
                mark = getattr(exc, 'problem_mark', None)
                where = f' (line {mark.line + 1}, column {mark.column + 1})' if mark else ''
                problem = getattr(exc, 'problem', None) or _one_line(exc)
                return f'parameter file {path} is not valid YAML: {problem}{where}'
    return None


def spin(node: Node) -> None:
    """
    Spin ``node`` until its context shuts down.

    Every node runs on rclpy's ``EventsExecutor`` (C++ event queue: no wait set rebuilt
    per callback), which halves the per-message overhead of ``SingleThreadedExecutor``
    on this stack's small messages; ``AUV_EXECUTOR=single`` selects the latter. The loop
    of ``spin_once`` calls with a 0.1 s timeout ends within 0.1 s of a shutdown from the
    SIGTERM handler (``EventsExecutor.spin`` does not return on a shutdown from a signal
    handler in rclpy 7.1.6).
    """
    import os
    if os.environ.get('AUV_EXECUTOR', 'events') == 'single':
        from rclpy.executors import SingleThreadedExecutor
        executor: Any = SingleThreadedExecutor(context=node.context)
    else:
        from rclpy.experimental import EventsExecutor
        executor = EventsExecutor(context=node.context)
    executor.add_node(node)
    try:
        while node.context.ok():
            executor.spin_once(timeout_sec=0.1)
    finally:
        executor.shutdown()


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__
