"""
``auv analyze``: bag metrics checked against independent computations.

The metrics of a hand-made bag against hand computation, the in-memory path of
``auv campaign`` against the bag path, timing against the sensor emulator's own counters.
"""

import json
import math
import os
import shutil

from auv_control.analysis.bag_metrics import analyze, analyze_bag
from auv_control.analysis.run_data import RunCollector
from auv_control.bag.writer import BagError, BagWriter
from auv_control.metrics import tracking_summary
from auv_control.runner import HeadlessGraph, resolve_graph, run_metadata
from auv_msgs_py import convert
from auv_msgs_py.samples import BodyWrench, ReferenceSample, VehicleState
from auv_msgs_py.topics import topic, TOPICS
import pytest
from rclpy.serialization import serialize_message
import yaml

MS = 1_000_000
T0 = 1_000_000_000  # first stamp of the hand-made bag (1 s)
PERIOD = 40 * MS
DEPTH_E = [0.3, -0.4, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5]  # per truth tick
FORCE = [10.0, 10.0, 44.0, 44.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0]


def _write(bag, key, log_ns, msg):
    bag.write(topic(key).name, log_ns, serialize_message(msg))


@pytest.fixture(scope='module')
def hand_bag(tmp_path_factory):
    """
    11 ticks of 40 ms from t = 1 s, the true state of tick 5 lost.

    Truth: depth 2 m + DEPTH_E, yaw +179 deg against a reference of -179 deg (a -2 deg
    error once wrapped), logged 2 ms after its stamp. Estimate: truth depth + 1 cm.
    Wrench: FORCE (44 N = Leonard's limit) logged 9 ms after the stamp. Pressure: logged
    5 ms after the stamp, missing at tick 7, twice at tick 8. One event at tick 3.
    """
    path = tmp_path_factory.mktemp('hand') / 'hand'
    bag = BagWriter(path)
    for key, spec in TOPICS.items():
        bag.add_topic(spec.name, spec.msg_type)
    info = yaml.safe_dump({'node': 'plant', 'model': 'leonard', 'seed': 5, 'parameters': {
        'leonard.max_heave_force_n': 44.0, 'leonard.max_yaw_torque_nm': 13.0}})
    _write(bag, 'run_info', 0, convert.run_info_msg(info))
    truth_ticks = [k for k in range(11) if k != 5]
    for k in range(11):
        s = T0 + k * PERIOD
        _write(bag, 'reference', s, convert.trajectory_from_reference(
            ReferenceSample(depth_m=2.0, yaw_rad=math.radians(-179.0)), s))
        if k in truth_ticks:
            i = truth_ticks.index(k)
            state = VehicleState(depth_m=2.0 + DEPTH_E[i], yaw_rad=math.radians(179.0))
            _write(bag, 'truth', s + 2 * MS, convert.odometry_from_state(state, s))
            est = VehicleState(depth_m=state.depth_m + 0.01, yaw_rad=state.yaw_rad)
            _write(bag, 'estimate', s + 4 * MS, convert.odometry_from_state(est, s, 'estimate'))
            _write(bag, 'wrench', s + 9 * MS, convert.wrench_from_command(
                BodyWrench(force_z_n=FORCE[i]), s))
        if k != 7:
            from auv_msgs_py.samples import PressureSample
            for _ in range(2 if k == 8 else 1):
                _write(bag, 'pressure', s + 5 * MS, convert.fluid_pressure_from_sample(
                    PressureSample(101325.0), s))
        if k == 3:
            _write(bag, 'events', s, convert.diagnostic_array(s, [convert.diagnostic_status(
                'plant: payload', convert.OK, 'payload hanging', values={'depth_m': '2'})]))
    for level, text in ((convert.OK, 'law nlpid'), (convert.WARN, 'stale input')):
        _write(bag, 'diagnostics', T0, convert.diagnostic_array(T0, [
            convert.diagnostic_status('controller: controller', level, text,
                                      values={'law': 'nlpid'})]))
    bag.close()
    return path


def test_hand_made_bag_gives_the_hand_computed_numbers(hand_bag):
    result = analyze_bag(hand_bag)
    m = result.metrics
    assert result.complete and m.notes == []
    assert m.run == {'mode': 'launch', 'model': 'leonard', 'seed': '5',
                     'controller': 'nlpid'}
    assert m.period_s == pytest.approx(0.04) and m.ticks == 10 and m.missing_ticks == 1
    assert m.window_s == pytest.approx((0.0, 0.4))
    flat = m.flat()
    n = len(DEPTH_E)
    assert flat['depth.rmse_m'] == pytest.approx(math.sqrt(sum(e * e for e in DEPTH_E) / n))
    assert flat['depth.rmse_m'] == pytest.approx(math.sqrt(0.05))
    assert flat['depth.mean_m'] == pytest.approx(0.04)
    assert flat['depth.max_abs_m'] == pytest.approx(0.5)
    assert flat['depth.final_m'] == pytest.approx(0.5)
    assert flat['depth.iae_ms'] == pytest.approx(1.2 * 0.04)
    # 179 - (-179) = 358 deg is a -2 deg error once wrapped
    assert flat['yaw.rmse_deg'] == pytest.approx(2.0)
    assert flat['yaw.mean_deg'] == pytest.approx(-2.0)
    assert 'surge.rmse_mps' not in flat  # identically zero: not reported
    assert flat['estimate.depth.rmse_m'] == pytest.approx(0.01)
    assert flat['estimate.depth.mean_m'] == pytest.approx(0.01)
    assert flat['estimate.yaw.rmse_deg'] == pytest.approx(0.0, abs=1e-9)
    assert flat['effort.force_z.rms_n'] == pytest.approx(
        math.sqrt(sum(f * f for f in FORCE) / n))
    assert flat['effort.force_z.l2_n2s'] == pytest.approx(sum(f * f for f in FORCE) * 0.04)
    assert flat['effort.force_z.variation_nps'] == pytest.approx(68.0 / 0.4)
    assert flat['effort.force_z.max_abs_n'] == 44.0
    assert 'effort.torque_z.rms_nm' not in flat
    assert flat['saturation.fraction'] == pytest.approx(0.2)
    timing = {t.topic: t for t in m.timing}
    assert set(timing) == {'truth', 'estimate', 'pressure', 'reference', 'wrench'}
    p = timing['pressure']
    assert (p.messages, p.missing, p.duplicates) == (11, 1, 1)  # tick 7 lost; 5 not a tick
    assert p.max_gap_ms == pytest.approx(80.0)
    assert p.age_p50_ms == pytest.approx(5.0) and p.delay_max_ms == pytest.approx(3.0)
    w = timing['wrench']
    assert (w.messages, w.missing, w.age_max_ms) == (10, 0, pytest.approx(9.0))
    assert w.delay_p50_ms == pytest.approx(7.0) and w.delay_max_ms == pytest.approx(7.0)
    assert timing['reference'].age_max_ms == pytest.approx(0.0)
    assert timing['truth'].max_gap_ms == pytest.approx(80.0)
    assert flat['timing.missing_ticks'] == 1 and flat['timing.unanswered'] == 1
    assert flat['timing.delay_max_ms'] == pytest.approx(7.0)
    assert [(round(e.t_s, 9), e.source, e.message) for e in m.events] == \
        [(0.12, 'plant: payload', 'payload hanging')]
    (status,) = m.statuses
    assert (status.reports, status.worst_level, status.last_message) == (2, 1, 'stale input')


def test_window_selects_the_ticks_and_rejects_an_empty_one(hand_bag):
    m = analyze_bag(hand_bag, start_s=0.3).metrics  # ticks 8, 9, 10 (0.32, 0.36, 0.40 s)
    assert m.window_s == pytest.approx((0.32, 0.40))
    assert m.axis('depth').samples == 3
    assert m.axis('depth').rmse == pytest.approx(math.sqrt(0.25 / 3))
    assert m.timing[0].messages == 10  # timing always covers the whole bag
    assert analyze_bag(hand_bag, 0.1, 0.2).metrics.axis('depth').samples == 2
    with pytest.raises(BagError, match='holds no true-state sample'):
        analyze_bag(hand_bag, start_s=5.0)


class _SnapshotBag:
    """A BagWriter that flushes at one true-state stamp and copies the file right then."""

    def __init__(self, path, custom_data, at_ns, copy_to):
        self.bag = BagWriter(path, custom_data=custom_data)
        self.path, self.at_ns, self.copy_to = self.bag.path, at_ns, copy_to

    def add_topic(self, *args):
        self.bag.add_topic(*args)

    def write(self, name, log_ns, data):
        self.bag.write(name, log_ns, data)
        if name == topic('truth').name and log_ns == self.at_ns:
            self.bag.flush()
            shutil.copytree(self.path, self.copy_to)  # what a kill right now leaves


def _nan_equal(a, b):
    assert a.keys() == b.keys()
    for k in a:
        assert (math.isnan(a[k]) and math.isnan(b[k])) or a[k] == b[k], k


@pytest.fixture(scope='module')
def faulty_run(tmp_path_factory):
    """4 s headless run, pressure 2 samples late and 10 % lost; collected in memory too."""
    tmp = tmp_path_factory.mktemp('runs')
    params = resolve_graph([], ['sensors:pressure.latency_samples:=2',
                                'sensors:pressure.dropout_probability:=0.1'], seed=3)
    bag = _SnapshotBag(tmp / 'run', run_metadata(params, 'sim'), 2 * 10**9, tmp / 'killed')
    graph = HeadlessGraph(params, serialize_message, bag)
    collector = RunCollector()
    collector.attach(graph)
    result = graph.run(4.0)
    bag.bag.close()
    return tmp, collector.data(), graph.stages['sensors'].faults['pressure'], result


def test_in_memory_metrics_equal_the_bag_metrics(faulty_run):
    tmp, data, _, _ = faulty_run
    memory = analyze(data, 1.0)
    from_bag = analyze_bag(tmp / 'run', 1.0).metrics
    _nan_equal(memory.flat(), from_bag.flat())
    assert memory.run == from_bag.run == {
        'mode': 'sim', 'model': 'leonard', 'seed': '3', 'controller': 'nlpid',
        'observer': 'high_gain', **{k: v for k, v in from_bag.run.items()
                                    if k == 'auv_control.version'}}
    # the same RMSE as the independent implementation auv sim prints (which starts its
    # window at the first reference, here 40 ms after the first true state: use it all)
    summary = tracking_summary(tmp / 'run')
    whole = analyze_bag(tmp / 'run').metrics
    assert whole.axis('depth').rmse == pytest.approx(summary.rmse_depth_m, rel=1e-12)
    assert whole.axis('yaw').rmse == pytest.approx(summary.rmse_yaw_deg, rel=1e-12)
    assert whole.axis('depth').samples == summary.samples


def test_timing_matches_the_sensor_emulator_counters(faulty_run):
    tmp, _, faults, result = faulty_run
    m = analyze_bag(tmp / 'run').metrics
    timing = {t.topic: t for t in m.timing}
    assert m.ticks == result.ticks == 101 and m.missing_ticks == 0
    p = timing['pressure']
    assert faults.dropped > 0
    assert p.messages == faults.published
    assert p.missing == result.ticks - faults.published  # lost, plus 2 still queued
    assert p.duplicates == 0
    assert p.age_p50_ms == pytest.approx(80.0) and p.age_max_ms == pytest.approx(80.0)
    assert timing['imu'].age_max_ms == 0.0 and timing['imu'].missing == 0
    # the estimate waits for the late pressure sample: 80 ms after its true state
    assert timing['estimate'].delay_p50_ms == pytest.approx(80.0)
    assert m.flat()['saturation.fraction'] == 0.0


def test_killed_bag_is_analyzed_up_to_its_last_chunk(faulty_run):
    tmp, _, _, _ = faulty_run
    killed = analyze_bag(tmp / 'killed')
    assert not killed.complete
    assert 'the file ends without a footer' in killed.metrics.notes[0]
    assert 'auv bag reindex' in killed.metrics.notes[0]
    last_s = killed.metrics.series['depth [m]']['t_s'][-1]  # its last reference
    assert 1.8 < last_s < 2.0
    full = analyze_bag(tmp / 'run', end_s=last_s).metrics
    assert killed.metrics.axis('depth').rmse == full.axis('depth').rmse
    assert killed.metrics.axis('yaw').samples == full.axis('yaw').samples > 40


def test_remus_bag_reports_fins_thrust_surge_and_saturation(tmp_path):
    params = resolve_graph([os.path.join(os.path.dirname(__file__), '..', 'config',
                                         'remus_funnel_smc.yaml')], [], seed=1)
    bag = BagWriter(tmp_path / 'remus', custom_data=run_metadata(params, 'sim'))
    graph = HeadlessGraph(params, serialize_message, bag)
    commands = []
    graph.routes['actuators'].append(
        lambda msg: commands.append(convert.actuators_from_joint_state(msg)[1]) or [])
    graph.run(2.0)
    bag.close()
    m = analyze_bag(tmp_path / 'remus').metrics
    flat = m.flat()
    assert [a.axis for a in m.tracking] == ['depth', 'surge']  # no yaw reference or motion
    limits = params['plant']
    fin_deg, thrust_n = limits['remus.max_fin_angle_deg'], limits['remus.max_thrust_n']
    fins = [math.degrees(c.stern_plane_rad) for c in commands]
    assert flat['effort.stern_plane.max_abs_deg'] == pytest.approx(max(map(abs, fins)))
    assert flat['effort.propeller.rms_n'] == pytest.approx(
        math.sqrt(sum(c.thrust_n ** 2 for c in commands) / len(commands)))
    at_limit = sum(abs(math.degrees(c.stern_plane_rad)) >= fin_deg * (1 - 1e-9)
                   or abs(c.thrust_n) >= thrust_n * (1 - 1e-9) for c in commands)
    assert flat['saturation.fraction'] == pytest.approx(at_limit / len(commands))
    assert {e.channel: e.limit for e in m.effort}['propeller'] == thrust_n


class _Proc:
    """What ``auv ARGS`` did, run in this process (``main`` is the console entry point)."""

    def __init__(self, capsys, args):
        from auv_control.cli.main import main
        capsys.readouterr()
        self.returncode = main([str(a) for a in args])
        out = capsys.readouterr()
        self.stdout, self.stderr = out.out, out.err


def _auv(capsys, *args):
    return _Proc(capsys, args)


def test_analyze_cli_text_json_plot_and_comparison(hand_bag, faulty_run, tmp_path,
                                                   capsys):
    tmp, _, _, _ = faulty_run
    out = tmp_path / 'a.json'
    proc = _auv(capsys, 'analyze', str(tmp / 'run'), '--start', '1', '--json', str(out), '--plot',
                str(tmp_path / 'a.png'))
    assert proc.returncode == 0, proc.stderr
    assert 'tracking (truth - reference' in proc.stdout and 'saturation: 0.0 %' in proc.stdout
    (entry,) = json.loads(out.read_text())
    assert entry['complete'] and entry['window_s'] == pytest.approx([1.0, 4.0])
    for key in ('depth.rmse_m', 'yaw.rmse_deg', 'effort.force_z.l2_n2s',
                'effort.torque_z.l2_n2m2s', 'saturation.fraction'):
        assert key in entry['metrics'], key
    assert entry['metrics'] == pytest.approx(analyze_bag(tmp / 'run', 1.0).metrics.flat())
    assert (tmp_path / 'a.png').read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    both = _auv(capsys, 'analyze', str(tmp / 'run'), str(hand_bag), '--json', '-')
    assert both.returncode == 0
    assert [e['run']['mode'] for e in json.loads(both.stdout)] == ['sim', 'launch']
    table = _auv(capsys, 'analyze', str(tmp / 'run'), str(tmp / 'killed'))
    lines = table.stdout.splitlines()
    assert lines[0].split()[:3] == ['bag', 'mode', 'model']
    assert [ln.split()[0] for ln in lines[2:]] == ['run', 'killed']


@pytest.mark.parametrize('args, words', [
    (['analyze', 'missing_bag'], 'bag not found: missing_bag'),
    (['analyze', 'x', '--start', '3', '--end', '2'], 'the window needs 0 <= --start < --end'),
])
def test_analyze_cli_errors_are_one_line(args, words, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    proc = _auv(capsys, *args)
    assert proc.returncode == 2
    assert proc.stderr.strip().count('\n') == 0 and words in proc.stderr


def test_analyze_cli_window_error_is_one_line(hand_bag, capsys):
    proc = _auv(capsys, 'analyze', str(hand_bag), '--start', '9')
    assert proc.returncode == 2 and proc.stderr.count('\n') == 1
    assert 'holds no true-state sample (the run spans 0 .. 0.400 s)' in proc.stderr


@pytest.mark.parametrize('args', [['analyze'], ['bag'], ['bag', 'info'], ['bag', 'reindex']])
def test_every_analysis_command_has_help(args, capsys):
    from auv_control.cli.main import main
    with pytest.raises(SystemExit) as exc:
        main([*args, '--help'])
    assert exc.value.code == 0
    assert capsys.readouterr().out.startswith(f'usage: auv {" ".join(args)}')
