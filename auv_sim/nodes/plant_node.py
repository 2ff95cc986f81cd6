"""``plant`` node: the vehicle simulator ticking the loop at 25 Hz (or in lockstep)."""

from __future__ import annotations

import time
from typing import Any, Callable, List, Optional

from auv_msgs_py import convert
from auv_msgs_py.ros_node import message_class, run_node, StageNode
from auv_msgs_py.ros_qos import topic_qos
from auv_msgs_py.topics import topic
import rclpy

from ..stages import PlantStage


class PlantNode(StageNode):
    """
    Publishes the true state at each tick; holds the latest command (ZOH).

    Real time (default): ticks lie on an ideal grid (the first tick's clock time plus
    whole periods), as a sensor samples on its own clock: when the timer callback runs
    late (a loaded CPU), the missed ticks are produced at once with their own stamps
    instead of being lost. More than ``MAX_CATCH_UP`` missed ticks (the clock jumped, the
    process was stopped) resynchronize the grid, counted in the diagnostics.

    Lockstep (``lockstep``): simulated time starts at 0 and is published on ``/clock``
    every ``lockstep.clock_period_ticks`` ticks (each /clock message costs every node a
    callback; data stamps are exact regardless);
    the plant advances one period only when the command stamped with the previous tick
    has arrived (or ``lockstep.timeout_s`` of wall time passed, counted as a lockstep
    timeout), so the run is deterministic and as fast as the graph can go. With
    ``stop_after_s`` the plant stops after that much simulated time and exits.
    """

    #: the most missed ticks made up in one callback (1 s at 25 Hz)
    MAX_CATCH_UP = 25
    #: a tick due this soon is produced in the current timer callback [ns]
    EARLY_NS = 2_000_000

    def __init__(self, **kwargs: Any) -> None:
        self._lockstep = False
        super().__init__(PlantStage, **kwargs)
        p = self.param_values
        self.publish(self.stage.run_info())
        self._waiting = p['start.wait_for_subscribers'] > 0
        self._start_wall = time.monotonic()
        self._period_ns = int(round(1e9 / p['rate_hz']))
        self._next_ns = -1
        self.caught_up = 0
        self.resyncs = 0
        self.timeouts = 0
        self._stop_ns = int(round(p['stop_after_s'] * 1e9)) if p['stop_after_s'] > 0 else -1
        self._lockstep = bool(p['lockstep.enabled'])
        if self._lockstep:
            self._clock_pub = self.create_publisher(message_class(topic('clock').msg_type),
                                                    topic('clock').name, topic_qos('clock'))
            self._sim_ns = 0
            self._clock_every = int(p['lockstep.clock_period_ticks'])
            self._awaiting = -1
            self._last_tick_wall = time.monotonic()
            self.create_timer(0.005, self._lockstep_poll)
        else:
            self.create_timer(1.0 / p['rate_hz'], self._tick)

    def now_ns(self) -> int:
        """Return simulated time in lockstep, else the node clock."""
        if self._lockstep:
            return self._sim_ns
        return super().now_ns()

    def _ready(self) -> bool:
        """Return True once the graph listens (see ``start.wait_for_subscribers``)."""
        want = self.param_values['start.wait_for_subscribers']
        if (self.count_subscribers(topic('truth').name) >= want
                and self.count_publishers(topic('wrench').name) >= 1):
            return True
        if time.monotonic() - self._start_wall > self.param_values['start.wait_timeout_s']:
            self.get_logger().warning(f'starting without {want} subscribers on the true state')
            return True
        return False

    def _callback(self, key: str, method: Callable[[Any], list]) -> Callable:
        inner = super()._callback(key, method)
        if key not in ('wrench', 'actuators'):
            return inner

        def callback(msg: Any) -> None:
            inner(msg)
            if self._lockstep and self._awaiting >= 0 \
                    and self.stage.command_stamp_ns == self._awaiting:
                self._lockstep_tick()
        return callback

    # -- lockstep --------------------------------------------------------------------------
    def _lockstep_poll(self) -> None:
        if self._waiting:
            if not self._ready():
                return
            self._waiting = False
        if self._awaiting < 0:
            self._lockstep_tick()  # the first tick
        elif time.monotonic() - self._last_tick_wall > self.param_values['lockstep.timeout_s']:
            self.timeouts += 1
            self.get_logger().warning(f'lockstep timeout: no command for t = '
                                      f'{self._awaiting * 1e-9:.3f} s; ticking anyway')
            self._lockstep_tick()

    def _lockstep_tick(self) -> None:
        if 0 <= self._stop_ns < self._sim_ns:
            self._finish()
            return
        stamp = self._sim_ns
        if stamp == 0:
            self._first_tick_wall = time.monotonic()
        if self.stage.ticks % self._clock_every == 0:
            self._clock_pub.publish(convert.clock_msg(stamp))
        self._awaiting = stamp
        self._last_tick_wall = time.monotonic()
        self._sim_ns += self._period_ns
        self.publish(self.stage.tick(stamp))

    # -- real time -------------------------------------------------------------------------
    def _tick(self) -> None:
        now = self.now_ns()  # before the start gate's graph queries, which take ms
        if self._waiting:
            if not self._ready():
                return
            self._waiting = False
        if self._next_ns < 0 or now - self._next_ns > self.MAX_CATCH_UP * self._period_ns:
            if self._next_ns >= 0:
                self.resyncs += 1
                self.get_logger().warning('plant fell more than 1 s behind its tick grid; '
                                          'resynchronizing')
            self._next_ns = now
            self._first_ns = now
        due = 0
        # a tick due within EARLY_NS is produced now: the grid is anchored at the clock
        # time read in the first tick's callback, which trails the timer's own schedule
        # by that callback's latency; waiting for ``now >= due`` would then miss each
        # tick by microseconds and publish it one period late (measured before this:
        # the true state logged 41 ms after its stamp)
        while self._next_ns <= now + self.EARLY_NS:
            if 0 <= self._stop_ns < self._next_ns - self._first_ns:
                self._finish()
                return
            self.publish(self.stage.tick(self._next_ns))
            self._next_ns += self._period_ns
            due += 1
        self.caught_up += max(0, due - 1)

    def _finish(self) -> None:
        ticks = self.stage.ticks
        if self._lockstep and ticks > 1:
            wall_s = time.monotonic() - self._first_tick_wall
            sim_s = (ticks - 1) * self._period_ns * 1e-9
            self.get_logger().info(f'stop_after_s reached after {ticks} ticks; lockstep: '
                                   f'{sim_s:.2f} s simulated in {wall_s:.2f} s of wall time '
                                   f'({sim_s / wall_s:.2f}x real time)')
            return rclpy.try_shutdown(context=self.context)
        self.get_logger().info(f'stop_after_s reached after {ticks} ticks')
        rclpy.try_shutdown(context=self.context)

    def _publish_diagnostics(self) -> None:
        self.stage.node_counters = {'late_ticks_made_up': self.caught_up,
                                    'grid_resyncs': self.resyncs,
                                    'lockstep_timeouts': self.timeouts}
        super()._publish_diagnostics()


def main(args: Optional[List[str]] = None) -> int:
    """Run the plant node."""
    return run_node(PlantNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
