"""``auv replay``: republish a bag over DDS with its timing, or run a law over its stream."""

from __future__ import annotations

import argparse
import math
import os
import signal
import threading
import time
from typing import Any, Callable, Dict, List, Optional

from .common import CliError, guarded, Progress, table


def register(sub: argparse._SubParsersAction) -> None:
    """Register ``auv replay``."""
    p = sub.add_parser(
        'replay', help='republish a bag with its original timing, or run a law over it',
        description='Republish the recorded topics of a bag over DDS (ROS_DOMAIN_ID) with '
                    'their recorded timing, so nodes can run on recorded data; or, with '
                    '--through, run a control law (and observer) headless over the '
                    'recorded sensor stream and compare its commands with the recorded '
                    'ones. See docs/campaign.md.')
    p.add_argument('bag', metavar='BAG', help='bag directory')
    p.add_argument('--rate', type=float, default=1.0, metavar='FACTOR',
                   help='playback speed factor (2 = twice as fast; default 1)')
    p.add_argument('--start-offset', type=float, default=0.0, metavar='S',
                   help='start S seconds into the bag (default 0)')
    p.add_argument('--topics', default=None, metavar='KEY,...',
                   help='topic keys to replay (truth, pressure, imu, ...; default: all)')
    p.add_argument('--loop', action='store_true', help='play again from the start, until '
                   'Ctrl-C')
    p.add_argument('--clock', action='store_true',
                   help='publish /clock from the recorded times (for use_sim_time nodes); a '
                        'recorded /clock is then not replayed')
    p.add_argument('--delay', type=float, default=0.5, metavar='S',
                   help='wait S seconds after creating the publishers, for discovery '
                        '(default 0.5)')
    p.add_argument('--through', default=None, metavar='CONTROLLER[,OBSERVER]',
                   help="no DDS: run this law (and observer; default the bag's) over the "
                        'recorded sensor stream and compare with the recorded commands')
    p.add_argument('--bag', dest='out', default=None, metavar='DIR',
                   help='with --through: write the new estimate and commands with the '
                        'recorded stream into this new bag')
    p.add_argument('--quiet', action='store_true', help='no progress output')
    p.set_defaults(func=run)


@guarded
def run(args: argparse.Namespace) -> int:
    """Run ``auv replay``."""
    if args.through is not None:
        return _through(args)
    if args.out is not None:
        raise CliError('--bag is for --through (a DDS replay writes no bag; record it with '
                       'the recorder node)')
    return _publish(args)


def _through(args: argparse.Namespace) -> int:
    from rclpy.serialization import deserialize_message, serialize_message

    from auv_msgs_py.ros_node import message_class

    from ..replay import replay_through

    if (args.rate != 1.0 or args.start_offset != 0.0 or args.topics or args.loop
            or args.clock):
        raise CliError('--through runs headless over the whole bag: --rate, --start-offset, '
                       '--topics, --loop and --clock do not apply')
    law, _, observer = args.through.partition(',')
    if not law.strip():
        raise CliError('--through needs a controller, e.g. --through nlpid or '
                       '--through pd,high_gain')
    classes: Dict[str, Any] = {}

    def deserialize(raw: bytes, msgtype: str) -> Any:
        cls = classes.get(msgtype)
        if cls is None:
            cls = classes[msgtype] = message_class(msgtype)
        return deserialize_message(raw, cls)

    res = replay_through(args.bag, law.strip(), observer.strip() or None, deserialize,
                         serialize_message, args.out,
                         Progress('auv replay', not args.quiet))
    print(f'auv replay --through {res.controller},{res.observer}: {res.messages} recorded '
          f'messages (recorded with {res.recorded_controller},{res.recorded_observer}); '
          f'{res.new_commands} new commands, {res.recorded_commands} recorded, '
          f'{res.matched} compared by stamp on {res.command_topic}')
    shown = [a for a in res.axes if a.rms_recorded > 0 or a.rms_new > 0]
    rows = [(a.axis, _f(a.rms_diff), _f(a.max_diff), _f(a.correlation, 4),
             _f(a.rms_recorded), _f(a.rms_new)) for a in shown]
    zero = [a.axis for a in res.axes if a not in shown]
    print(table(('axis', 'RMS difference', 'max |difference|', 'correlation',
                 'RMS recorded', 'RMS new'), rows, 'lrrrrr'))
    if zero:
        print(f'zero in both: {", ".join(zero)}')
    print('commands identical to the recorded ones: '
          + ('yes, bit for bit' if res.identical else 'no'))
    if res.bag_path:
        print(f'bag: {res.bag_path}')
    return 0


def _f(value: float, digits: int = 4) -> str:
    return 'n/a' if not math.isfinite(value) else f'{value:.{digits}g}'


def _publish(args: argparse.Namespace) -> int:
    import rclpy
    from rclpy.context import Context
    from rclpy.qos import QoSProfile
    from rclpy.signals import SignalHandlerOptions

    from auv_msgs_py.ros_node import message_class
    from auv_msgs_py.ros_qos import topic_qos
    from auv_msgs_py.topics import topic, topic_by_name, TOPICS
    from auv_msgs_py import convert

    from ..replay import bag_topics, play, recorded

    if not (args.rate > 0 and math.isfinite(args.rate)):
        raise CliError(f'--rate must be > 0, got {args.rate}')
    if not (args.start_offset >= 0 and math.isfinite(args.start_offset)):
        raise CliError(f'--start-offset must be >= 0, got {args.start_offset}')
    if not (0 <= args.delay <= 60):
        raise CliError(f'--delay must be in [0, 60] s, got {args.delay}')
    span = bag_topics(args.bag)
    present = {n for n, (_, count) in span.topics.items() if count > 0}
    names = [n for n in span.topics if n in present]
    if args.topics is not None:
        keys = [k.strip() for k in args.topics.split(',') if k.strip()]
        unknown = [k for k in keys if k not in TOPICS]
        if unknown:
            raise CliError(f'unknown topic key(s) {", ".join(unknown)}; keys: '
                           f'{", ".join(TOPICS)}')
        names = [topic(k).name for k in keys if topic(k).name in present]
        missing = [k for k in keys if topic(k).name not in present]
        if missing:
            raise CliError(f'the bag has no {", ".join(missing)} topic (messages); it has '
                           f'{", ".join(sorted(present))}')
    clock_name = topic('clock').name
    if args.clock:
        names = [n for n in names if n != clock_name]
    length_s = (span.end_ns - span.start_ns) * 1e-9
    if args.start_offset > length_s:
        raise CliError(f'--start-offset {args.start_offset:g} s is past the end of the bag '
                       f'({length_s:.3f} s long)')
    if not names:
        raise CliError('nothing to replay: no topic selected')
    origin_ns = span.start_ns + int(round(args.start_offset * 1e9))

    ctx = Context()
    rclpy.init(context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    previous = None
    if threading.current_thread() is threading.main_thread():  # SIGTERM stops it as Ctrl-C
        previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        node = rclpy.create_node(f'auv_replay_{os.getpid()}', context=ctx)
        pubs: Dict[str, Any] = {}
        for name in names:
            msgtype = span.topics[name][0]
            try:
                qos: Any = topic_qos(topic_by_name(name).key)
            except KeyError:
                qos = QoSProfile(depth=10)
            pubs[name] = node.create_publisher(message_class(msgtype), name, qos)
        clock_cb: Optional[Callable[[int], None]] = None
        if args.clock:
            clock_pub = node.create_publisher(message_class(topic('clock').msg_type),
                                              clock_name, topic_qos('clock'))
            clock_cb = lambda stamp_ns: clock_pub.publish(convert.clock_msg(stamp_ns))  # noqa

        if args.delay > 0:
            time.sleep(args.delay)
        if not args.quiet:
            looping = ', looping (Ctrl-C stops)' if args.loop else ''
            print(f'auv replay: {len(names)} topics, {length_s - args.start_offset:.2f} s of '
                  f'recording at rate {args.rate:g}{looping}', flush=True)
        total = 0
        clocks = 0
        loops = 0
        wall = 0.0
        late = 0.0
        while True:
            stats = play(recorded(args.bag, names, origin_ns),
                         lambda rec: pubs[rec.topic].publish(rec.data), args.rate, origin_ns,
                         clock_cb, lambda: not ctx.ok())
            total += stats.messages
            clocks += stats.clock_messages
            wall += stats.wall_time_s
            late = max(late, stats.max_late_s)
            loops += 1
            if not args.loop or stats.stopped:
                break
        time.sleep(0.2)  # let reliable subscribers take the last messages
        lines: List[str] = [f'auv replay: {total} messages published in {wall:.2f} s'
                            + (f' and {clocks} {clock_name}' if args.clock else '')
                            + (f' ({loops} loops)' if loops > 1 else '')
                            + f', worst lateness {1e3 * late:.1f} ms']
        print('\n'.join(lines))
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    return 0


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt()
