"""``auv replay``: timing of the DDS replay, laws through a recorded stream, errors."""

import statistics
import threading
import time

from auv_control.bag.reader import canonical_payloads
from auv_control.bag.writer import BagWriter
from auv_control.cli.main import main
from auv_msgs_py import convert
from auv_msgs_py.samples import VehicleState
from auv_msgs_py.topics import topic
import pytest

#: irregular spacing (ms) of the test bag: the replay must keep each interval
INTERVALS_MS = [20, 60, 35, 80, 45, 25, 70, 30, 55, 40] * 3


def _auv(capsys, *args):
    status = main([str(a) for a in args])
    out = capsys.readouterr()
    return status, out.out, out.err


@pytest.fixture(scope='module')
def sim_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('replay') / 'sim'
    assert main(['sim', '--duration', '3', '--seed', '4', '--bag', str(path), '--quiet']) == 0
    return path


def _timing_bag(path):
    from rclpy.serialization import serialize_message
    bag = BagWriter(path)
    spec = topic('truth')
    bag.add_topic(spec.name, spec.msg_type)
    log_ns = 1_000_000_000
    for i in range(len(INTERVALS_MS) + 1):
        msg = convert.odometry_from_state(VehicleState(depth_m=0.01 * i), i * 40_000_000)
        bag.write(spec.name, log_ns, serialize_message(msg))
        if i < len(INTERVALS_MS):
            log_ns += INTERVALS_MS[i] * 1_000_000
    bag.close()
    return path


def _replayed_intervals_ms(bag, rate):
    """Replay ``bag`` in a thread, subscribe here; return {message index: receive time}."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from auv_msgs_py.ros_node import message_class
    from auv_msgs_py.ros_qos import topic_qos

    ctx = Context()
    rclpy.init(context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    received = {}
    try:
        node = rclpy.create_node('replay_timing_probe', context=ctx)
        spec = topic('truth')

        def on_msg(msg):
            received[convert.ns_from_time(msg.header.stamp) // 40_000_000] = time.monotonic()

        node.create_subscription(message_class(spec.msg_type), spec.name, on_msg,
                                 topic_qos('truth'))
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        status = []
        player = threading.Thread(target=lambda: status.append(main(
            ['replay', str(bag), '--rate', str(rate), '--delay', '1.0', '--quiet'])))
        player.start()
        deadline = time.monotonic() + 15.0
        while (player.is_alive() or len(received) <= len(INTERVALS_MS)) \
                and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.002)
        player.join(timeout=5.0)
        assert status == [0]
        executor.shutdown()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    # intervals between consecutive messages both received (discovery may lose the first)
    return [(received[i + 1] - received[i]) * 1e3 for i in range(len(INTERVALS_MS))
            if i in received and i + 1 in received]


def test_replay_keeps_the_recorded_intervals_and_rate_scales_them(tmp_path, capsys):
    bag = _timing_bag(tmp_path / 'timing')
    for rate in (1.0, 2.0):
        got = _replayed_intervals_ms(bag, rate)
        assert len(got) >= len(INTERVALS_MS) - 3, got
        want = [INTERVALS_MS[i] / rate for i in range(len(INTERVALS_MS))][-len(got):]
        errors = [abs(g - w) for g, w in zip(got, want)]
        assert statistics.median(errors) < 3.0, (rate, got)
        # the spacing itself is kept, not only its mean: intervals 20..80 ms stay apart
        assert statistics.median(got) == pytest.approx(statistics.median(want), abs=3.0)
    capsys.readouterr()


def test_through_the_recorded_law_gives_the_recorded_commands(sim_bag, tmp_path, capsys):
    status, out, err = _auv(capsys, 'replay', sim_bag, '--through', 'nlpid,high_gain',
                            '--bag', tmp_path / 'same', '--quiet')
    assert status == 0, err
    assert 'commands identical to the recorded ones: yes, bit for bit' in out
    names = [topic(k).name for k in ('wrench', 'estimate', 'observer_gain', 'pressure')]
    assert canonical_payloads(tmp_path / 'same', names) == canonical_payloads(sim_bag, names)


def test_through_another_law_differs_and_says_how_much(sim_bag, tmp_path, capsys):
    status, out, err = _auv(capsys, 'replay', sim_bag, '--through', 'pd', '--quiet')
    assert status == 0, err
    assert 'commands identical to the recorded ones: no' in out
    row = next(line for line in out.splitlines() if line.startswith('force_z_n'))
    rms_diff, max_diff, corr = (float(v) for v in row.split()[1:4])
    assert 0 < rms_diff <= max_diff and 0.5 < corr <= 1.0


def test_replay_errors_are_one_line(sim_bag, tmp_path, capsys):
    bare = BagWriter(tmp_path / 'bare')
    bare.close()
    for args, words in (
            (['--topics', 'truth,warp'], 'unknown topic key(s) warp'),
            (['--topics', 'velocity'], 'the bag has no velocity topic'),
            (['--rate', '0'], '--rate must be > 0'),
            (['--start-offset', '99'], 'past the end of the bag'),
            (['--through', 'warp'], 'warp'),
            (['--through', 'pd', '--rate', '2'], 'do not apply')):
        status, _, err = _auv(capsys, 'replay', sim_bag, *args)
        assert status == 2, (args, err)
        assert words in err and 'Traceback' not in err, err
        assert len(err.strip().splitlines()) == 1, err
    status, _, err = _auv(capsys, 'replay', tmp_path / 'bare', '--through', 'pd')
    assert status == 2 and 'no run metadata' in err
    status, _, err = _auv(capsys, 'replay', tmp_path / 'missing')
    assert status == 2 and 'bag not found' in err
