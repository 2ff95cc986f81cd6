"""
Fault injection on the real node processes (``auv launch``), checked on the bag.

- A sensor topic silenced for 1 s (SIGSTOP/SIGCONT of the sensors process).
- The recorder SIGKILLed (``auv bag reindex`` recovers all but its last flush period)
  or SIGINTed (the bag is complete) mid-run; a witness subscriber in this process keeps
  every true-state stamp the plant published, to count what the bag lost.
- The controller killed and restarted in a lockstep run (the nodes are started here, as
  ``auv launch`` starts them, so one can be restarted by PID).
- The pressure topic flooded at 100x its rate with stale stamps.

Every run has its own ``ROS_DOMAIN_ID`` in 150..199 (:func:`_domain`), disjoint from the
1..101 of ``test_e2e.py``, ``conftest.py`` and ``auv launch --domain-id auto``. Fast DDS
maps domain d to UDP ports 7400 + 250 d and up; d <= 232 keeps them below 65535.
"""

import os
import signal
import subprocess
import sys
import threading
import time

from auv_control.bag.reader import read_messages
from auv_control.graph_probe import run_graph
from auv_msgs_py.topics import topic
import pytest

pytestmark = pytest.mark.e2e

#: The loop period at 25 Hz [ns].
PERIOD_NS = 40_000_000


def _domain(index: int) -> int:
    """Return this test run's domain for run ``index`` (0..9): 150..199."""
    return 150 + 10 * (os.getpid() % 5) + index


def _env(domain: int) -> dict:
    return dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')


def _stamp(msg) -> int:
    st = msg.header.stamp
    return st.sec * 1_000_000_000 + st.nanosec


def _stamps(bag, key: str) -> list:
    return [_stamp(m) for _, _, m in read_messages(bag, [topic(key).name])]


def _auv(*args, env, timeout=60):
    return subprocess.run([sys.executable, '-m', 'auv_control.cli.main', *args],
                          capture_output=True, text=True, timeout=timeout, env=env)


class Witness:
    """
    Subscribe to a topic of the graph from this process; keep every header stamp.

    Its own rclpy context on the run's domain, spun in a thread; :meth:`close` ends it.
    """

    def __init__(self, domain: int, key: str) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        from auv_msgs_py.ros_node import message_class
        from auv_msgs_py.ros_qos import topic_qos

        self.stamps = []
        self._ctx = Context()
        rclpy.init(context=self._ctx, domain_id=domain)
        self._node = rclpy.create_node('fault_witness', context=self._ctx)
        self._node.create_subscription(message_class(topic(key).msg_type), topic(key).name,
                                       lambda m: self.stamps.append(_stamp(m)),
                                       topic_qos(key))
        self._executor = SingleThreadedExecutor(context=self._ctx)
        self._executor.add_node(self._node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set() and self._ctx.ok():
            self._executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        """Stop spinning and shut the context down."""
        import rclpy
        self._stop.set()
        self._thread.join(5.0)
        self._executor.shutdown()
        self._node.destroy_node()
        rclpy.try_shutdown(context=self._ctx)


def _signal_recorder(tmp_path, index, sig):
    """Run a real-time graph; 4 s in, send ``sig`` to its recorder; return what happened."""
    domain = _domain(index)
    bag = tmp_path / 'run'
    sent = {}

    def inject(pids):
        time.sleep(4.0)
        sent['ns'] = time.time_ns()  # stamps are system time in a real-time graph
        os.kill(pids['recorder'], sig)  # a process of the launch we started

    witness = Witness(domain, 'truth')
    try:
        run = run_graph(30.0, bag=bag, domain=domain, env=_env(domain), on_start=inject,
                        run_timeout_s=60.0)
    finally:
        witness.close()
    return run, sorted(set(witness.stamps)), sent['ns']


def test_recorder_sigkill_loses_at_most_the_last_flush(tmp_path):
    run, published, kill_ns = _signal_recorder(tmp_path, 1, signal.SIGKILL)
    assert run.returncode == 1 and 'node recorder died' in run.output, run.output[-2000:]
    assert not (run.bag / 'metadata.yaml').exists()  # killed: nothing finished the bag
    env = _env(_domain(1))
    fixed = _auv('bag', 'reindex', str(run.bag), env=env)
    assert fixed.returncode == 0 and 'metadata.yaml written' in fixed.stdout, fixed.stderr
    info = _auv('bag', 'info', str(run.bag), '--check', env=env)
    assert info.returncode == 0, info.stdout + info.stderr
    recorded = _stamps(run.bag, 'truth')
    assert recorded == sorted(set(recorded)), 'duplicate or reordered ticks'
    before_kill = [s for s in published if s <= kill_ns]
    assert len(before_kill) > 50, 'the witness saw too little of the run'
    # the bag is a prefix of what the plant published: nothing missing inside it
    assert [s for s in published if recorded[0] <= s <= recorded[-1]] == recorded
    assert recorded[0] <= before_kill[0]  # the plant waited for the recorder
    lost = [s for s in before_kill if s > recorded[-1]]
    lost_s = (kill_ns - recorded[-1]) * 1e-9
    print(f'SIGKILL: {len(lost)} of {len(before_kill)} ticks published before the kill '
          f'lost, last recorded tick {lost_s:.3f} s before the kill')
    assert lost_s <= 1.5, lost_s
    assert len(lost) <= 1.5 * 25 + 1, len(lost)


def test_recorder_sigint_leaves_a_complete_bag(tmp_path):
    run, published, int_ns = _signal_recorder(tmp_path, 2, signal.SIGINT)
    assert 'node recorder died (exit status 0)' in run.output, run.output[-2000:]
    info = _auv('bag', 'info', str(run.bag), '--check', env=_env(_domain(2)))
    assert info.returncode == 0, info.stdout + info.stderr  # finished: summary, metadata
    recorded = _stamps(run.bag, 'truth')
    assert recorded == sorted(set(recorded))
    before_stop = [s for s in published if s <= int_ns]
    assert len(before_stop) > 50
    # every tick published before the stop is in the bag (0.1 s for the last deliveries)
    missing = [s for s in before_stop if s not in set(recorded) and s < int_ns - 100_000_000]
    print(f'SIGINT: {len(recorded)} ticks recorded, {len(before_stop)} published before the '
          f'signal, last recorded {(int_ns - recorded[-1]) * 1e-9:.3f} s before it, '
          f'{len(missing)} missing')
    assert not missing, missing[:5]
    assert [s for s in published if recorded[0] <= s <= recorded[-1]] == recorded
