"""
``auv launch``: start the whole graph as separate processes, as ``ros2 launch`` would.

Every node runs as its own process (``python -m <module> --ros-args ...``, the same
entry point as its console script), all on one ``ROS_DOMAIN_ID``. The launcher starts
the recorder and the data-driven nodes first, waits until its own view of the ROS graph
shows every expected publisher and subscription (so no early sample is lost), then
starts the plant, whose timer ticks the loop. At ``--duration`` or Ctrl-C it stops the
plant first and the recorder last (SIGINT, then SIGTERM/SIGKILL after a timeout), so
the bag holds every tick, reports any node that died, and prints the run's summary.
The plant itself waits (``start.wait_for_subscribers``) until the sensors and the
recorder are subscribed to it, so the first tick is not lost either.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import random
import signal
import subprocess
import sys
import time
from typing import Dict, List, Optional, Sequence

from .common import CliError, guarded
from .sim import add_graph_options

#: Executable name -> module (the console scripts of setup.py point at the same mains).
NODE_MODULES: Dict[str, str] = {
    'recorder': 'auv_control.nodes.recorder_node',
    'controller': 'auv_control.nodes.controller_node',
    'observer': 'auv_control.nodes.observer_node',
    'reference': 'auv_control.nodes.reference_node',
    'sensors': 'auv_sim.nodes.sensors_node',
    'plant': 'auv_sim.nodes.plant_node',
}


def register(sub: argparse._SubParsersAction) -> None:
    """Register ``auv launch``."""
    p = sub.add_parser('launch', help='start the whole graph as separate ROS 2 processes',
                       description=__doc__.strip().split('\n\n')[0])
    add_graph_options(p)
    p.add_argument('--domain-id', default='auto',
                   help="ROS_DOMAIN_ID for every process, or 'auto' to pick a free one")
    p.add_argument('--startup-timeout', type=float, default=30.0, metavar='S',
                   help='how long to wait for the graph to connect (default: 30 s)')
    p.add_argument('--no-summary', action='store_true', help='do not print the RMSE summary')
    p.add_argument('--lockstep', action='store_true',
                   help='simulated time: the plant publishes /clock and advances one period '
                        'only when the previous command has arrived; --duration is then '
                        'simulated seconds and the run is deterministic for a seed')
    p.set_defaults(func=run)


def pick_domain_id(rng: Optional[random.Random] = None, tries: int = 6) -> int:
    """Return a ROS domain id in 1..100 on which no other participant is seen."""
    import rclpy
    from rclpy.context import Context

    rng = rng or random.Random(os.getpid() ^ int(time.time()))
    candidates = rng.sample(range(1, 101), tries)
    for domain in candidates:
        ctx = Context()
        rclpy.init(context=ctx, domain_id=domain)
        try:
            node = rclpy.create_node('auv_domain_probe', context=ctx)
            deadline = time.monotonic() + 0.6
            busy = False
            while time.monotonic() < deadline and not busy:
                time.sleep(0.1)
                busy = len(node.get_node_names()) > 1
            node.destroy_node()
        finally:
            rclpy.shutdown(context=ctx)
        if not busy:
            return domain
    return candidates[-1]


def _die_with_parent() -> None:
    """In the child: get SIGTERM when the launcher dies, even by SIGKILL (Linux)."""
    try:
        import ctypes
        ctypes.CDLL('libc.so.6', use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass  # not Linux: the launcher's own signal handling still stops the graph


def _sigterm_to_interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt()


def node_command(name: str, params_files: Sequence[str], overrides: Dict[str, object]
                 ) -> List[str]:
    """Return the command line of one node process."""
    cmd = [sys.executable, '-m', NODE_MODULES[name], '--ros-args', '-r', f'__node:={name}']
    for f in params_files:
        cmd += ['--params-file', f]
    for key, value in overrides.items():
        text = ('true' if value else 'false') if isinstance(value, bool) else str(value)
        cmd += ['-p', f'{key}:={text}']
    return cmd


def expected_endpoints() -> Dict[str, tuple]:
    """Return ``{topic name: (publishers, subscribers)}`` before the plant starts."""
    from auv_msgs_py.topics import topic

    from ..runner import GRAPH_STAGES

    counts: Dict[str, list] = {}
    for stage in GRAPH_STAGES:
        if stage.NODE == 'plant':
            continue
        for key in stage.OUTPUTS:
            counts.setdefault(topic(key).name, [0, 0])[0] += 1
        for key in stage.INPUTS:
            counts.setdefault(topic(key).name, [0, 0])[1] += 1
    for entry in counts.values():
        entry[1] += 1  # the recorder subscribes to every topic
    return {k: tuple(v) for k, v in counts.items()}


def wait_for_graph(domain: int, timeout_s: float, procs: Dict[str, subprocess.Popen]) -> None:
    """Block until every expected endpoint is visible, or raise :class:`CliError`."""
    import rclpy
    from rclpy.context import Context

    want = expected_endpoints()
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    try:
        node = rclpy.create_node('auv_launch_monitor', context=ctx)
        deadline = time.monotonic() + timeout_s
        missing: List[str] = list(want)
        while time.monotonic() < deadline:
            dead = {n: p.returncode for n, p in procs.items() if p.poll() is not None}
            if dead:
                raise CliError('node(s) exited during start-up: ' + ', '.join(
                    f'{n} (status {s})' for n, s in dead.items()), 1)
            missing = [t for t, (pubs, subs) in want.items()
                       if node.count_publishers(t) < pubs or node.count_subscribers(t) < subs]
            if not missing:
                time.sleep(0.5)  # let the peers finish matching each other
                return
            time.sleep(0.1)
        raise CliError(f'graph not connected after {timeout_s:.0f} s; missing endpoints on '
                       f'{", ".join(missing)}', 1)
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def stop(procs: Dict[str, subprocess.Popen], order: Sequence[Sequence[str]],
         timeout_s: float = 10.0) -> None:
    """
    Stop the processes we started, group by group: SIGINT, then SIGTERM, then SIGKILL.

    The processes of one group get each signal together, so that (after the plant) the
    data-driven nodes stop at once: one by one, the controller would outlive its inputs
    by its watchdog timeout and record failsafe commands at the end of every run.
    """
    for group in order:
        live = [procs[n] for n in group if n in procs and procs[n].poll() is None]
        for sig, wait in ((signal.SIGINT, timeout_s), (signal.SIGTERM, 3.0),
                          (signal.SIGKILL, 3.0)):
            for proc in live:
                proc.send_signal(sig)
            deadline = time.monotonic() + wait
            for proc in live:
                try:
                    proc.wait(max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass
            live = [p for p in live if p.poll() is None]
            if not live:
                break


@guarded
def run(args: argparse.Namespace) -> int:
    """Run ``auv launch``."""
    from ..bag.recording import default_bag_path
    from ..bag.writer import update_custom_data
    from ..metrics import tracking_summary
    from ..runner import (GRAPH_NODES, resolve_graph, run_metadata, split_overrides,
                          stability_gate)

    if not args.duration > 0:
        raise CliError(f'--duration must be > 0, got {args.duration}')
    for f in args.params_file:
        if not Path(f).is_file():
            raise CliError(f'parameter file not found: {f}')
    resolved = resolve_graph(args.params_file, args.param, args.seed)  # validate first
    reason = stability_gate(resolved)
    if reason:
        raise CliError(reason)
    overrides = split_overrides(args.param, GRAPH_NODES)
    overrides['controller'].setdefault('vehicle', resolved['plant']['model'])
    for name in ('observer', 'controller'):  # the watchdog counts periods of the plant
        overrides[name].setdefault('watchdog.period_s', resolved[name]['watchdog.period_s'])
    if args.seed is not None:
        overrides['plant']['seed'] = overrides['sensors']['seed'] = args.seed
    bag = Path(args.bag) if args.bag else default_bag_path('bags', 'launch')
    if bag.exists():
        raise CliError(f'bag directory already exists: {bag}')
    try:
        bag.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CliError(f'cannot create {bag.parent}: {exc.strerror}') from None
    if not os.access(bag.parent, os.W_OK):
        raise CliError(f'bag directory {bag.parent} is not writable')
    overrides['recorder']['bag_path'] = str(bag)
    if args.lockstep:
        overrides['plant'].update({'lockstep.enabled': True,
                                   'stop_after_s': float(args.duration)})
        overrides['observer']['wait_for_command'] = True
        for name in GRAPH_NODES:
            if name != 'plant':
                overrides[name]['use_sim_time'] = True
    # the plant ticks only when the sensors and the recorder listen to it
    overrides['plant'].setdefault('start.wait_for_subscribers', 2)
    domain = pick_domain_id() if args.domain_id == 'auto' else int(args.domain_id)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env['PYTHONUNBUFFERED'] = '1'
    print(f'auv launch: ROS_DOMAIN_ID={domain}, bag {bag}', flush=True)
    procs: Dict[str, subprocess.Popen] = {}
    status = 0
    previous = signal.signal(signal.SIGTERM, _sigterm_to_interrupt)  # stop the graph cleanly
    try:
        for name in NODE_MODULES:
            if name == 'plant':
                wait_for_graph(domain, args.startup_timeout, procs)
            procs[name] = subprocess.Popen(node_command(name, args.params_file,
                                                        overrides[name]), env=env,
                                           preexec_fn=_die_with_parent)
        print(f'auv launch: graph running ({", ".join(procs)}), {args.duration:g} s'
              + (' of simulated time (lockstep)' if args.lockstep else ''), flush=True)
        # in lockstep the plant ends the run itself (stop_after_s); the wall limit is a guard
        deadline = time.monotonic() + (args.duration * 20.0 + 60.0 if args.lockstep
                                       else args.duration)
        while time.monotonic() < deadline:
            if args.lockstep and procs['plant'].poll() == 0:
                break
            dead = {n: p.returncode for n, p in procs.items() if p.poll() is not None}
            if dead:
                for n, s in dead.items():
                    print(f'auv launch: node {n} died (exit status {s})', file=sys.stderr)
                status = 1
                break
            time.sleep(0.05)
    except KeyboardInterrupt:
        print('auv launch: interrupted, stopping the graph', file=sys.stderr)
    finally:
        stop(procs, [['plant'], ['sensors', 'reference', 'observer', 'controller'],
                     ['recorder']])
        signal.signal(signal.SIGTERM, previous)
    bad = {n: p.returncode for n, p in procs.items() if p.returncode not in (0, -2)}
    if bad:
        print('auv launch: non-zero exit: ' + ', '.join(f'{n} ({s})' for n, s in bad.items()),
              file=sys.stderr)
        status = 1
    if (bag / 'metadata.yaml').exists():
        # the run's whole configuration, as auv sim stores it, so that auv rerun and
        # auv replay --through can re-create the run from the bag
        final = {node: {**values, **{k: v for k, v in overrides.get(node, {}).items()
                                     if k in values}}
                 for node, values in resolved.items()}
        update_custom_data(bag, run_metadata(final, 'lockstep' if args.lockstep else 'launch'))
        print(f'bag: {bag}')
        if not args.no_summary:
            print('\n'.join(tracking_summary(bag, args.skip_summary_s).lines()))
    else:
        print(f'auv launch: no finished bag at {bag} (if the recorder died, '
              f'auv bag reindex {bag} recovers what it wrote)', file=sys.stderr)
        status = 1
    return status
