"""The real ROS 2 graph (rclpy, loopback DDS, one domain per run): tracking, energy balance and
losses over the halved UDDS; determinism; composed == --processes; the colcon install runs a node;
namespaced graphs side by side; `ev node` and SIGINT.

Each expensive graph run happens once (module-scoped fixtures) and several things are checked on it.
"""
import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from ev_test_support import kill_if_running, wait_for

VENV = Path(sys.executable).parent.parent
EV = str(VENV / 'bin' / 'ev')
MPH_2 = 2 * 0.44704                  # EPA driver tolerance: +-2 mph ...
TOL_S = 1.0                          # ... within +-1 s
NS_STEPS = 1500
SHORT_STEPS = 3000


# ---------------------------------------------------------------------------------- helpers
def _inputs():
    from ev_core.cycles import load_cycle
    from ev_core.params import load_battery, load_inverter, load_motor, load_vehicle
    return (load_cycle('udds').scaled(0.5), load_vehicle(), load_battery(), load_motor('pmsm1'),
            load_motor('pmsm2'), load_inverter())


def simulate(strategy: str, max_steps=None) -> dict:
    from ev_core.closed_loop import simulate as sim
    cycle, veh, bat, front, rear, inv = _inputs()
    return sim(cycle, veh, bat, front, rear, inv, strategy, 0.1, max_steps=max_steps)[0]


def offline(strategy: str):
    from ev_core.drivetrain import Drivetrain
    from ev_core.engine import run_cycle
    cycle, veh, bat, front, rear, inv = _inputs()
    return run_cycle(cycle, Drivetrain.four_wheel(front, rear, inv), veh, bat, strategy, 0.1)


def ev_run(env: dict, *args) -> subprocess.Popen:
    return subprocess.Popen([EV, 'run', '--json', '--timeout', '300', *args], env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL)


def finish(p: subprocess.Popen, timeout=400) -> dict:
    out, err = p.communicate(timeout=timeout)
    assert p.returncode == 0, err[-3000:]
    return json.loads(out)


SCALARS = ('duration_s', 'distance_m', 'mean_beta', 'tracking_rms_error_mps', 'tracking_max_error_mps',
           'traction_shortfall_energy_j', 'time_over_voltage_limit_s')


def assert_same(a: dict, b: dict, rel=1e-9):
    """Two summaries agree: every energy, per-motor energy and scalar to ``rel``."""
    assert a['steps'] == b['steps']
    assert set(a['energy_j']) == set(b['energy_j'])
    for k in a['energy_j']:
        assert a['energy_j'][k] == pytest.approx(b['energy_j'][k], rel=rel, abs=1e-9), k
    for m in a['per_motor_energy_j']:
        for k, v in a['per_motor_energy_j'][m].items():
            assert v == pytest.approx(b['per_motor_energy_j'][m][k], rel=rel, abs=1e-9), (m, k)
    for k in SCALARS:
        assert a[k] == pytest.approx(b[k], rel=rel, abs=1e-12), k


def read_csv(path) -> dict[str, np.ndarray]:
    with open(path, newline='') as f:
        rows = list(csv.reader(f))
    head, data = rows[0], np.array(rows[1:], dtype=float)
    return {h: data[:, i] for i, h in enumerate(head)}


def within_driver_tolerance(t, v, v_ref, tol_v=MPH_2, tol_t=TOL_S):
    """Per actual sample i: is some reference sample j with |t_j - t_i| <= tol_t within tol_v?"""
    ok = np.zeros(len(t), dtype=bool)
    k = int(math.ceil(tol_t / np.min(np.diff(t)))) + 1
    for s in range(-k, k + 1):
        j = np.clip(np.arange(len(t)) + s, 0, len(t) - 1)
        ok |= (np.abs(t[j] - t) <= tol_t + 1e-9) & (np.abs(v_ref[j] - v) <= tol_v)
    return ok


def stop_with_sigint(p: subprocess.Popen, within_s=5.0):
    os.kill(p.pid, signal.SIGINT)
    t0 = time.monotonic()
    try:
        p.wait(timeout=within_s)
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait()
        pytest.fail(f'did not exit within {within_s} s of SIGINT')
    return time.monotonic() - t0, p.returncode


# ---------------------------------------------------------------------------------- 1. full cycle
@pytest.fixture(scope='module')
def full(tmp_path_factory, domains):
    """Full halved UDDS, composed lockstep, ELRS and ASS (two `ev run` subprocesses in their own
    domains, concurrently), and meanwhile the in-process references (closed loop, offline engine)."""
    tmp = tmp_path_factory.mktemp('full')
    elrs = ev_run(domains.set(domains.next_id()), '--summary-json', str(tmp / 'elrs.json'),
                  '--timeseries-csv', str(tmp / 'elrs.csv'))
    ass = ev_run(domains.set(domains.next_id()), '--strategy', 'ass')
    try:
        refs = {'sim': simulate('elrs'), 'offline_elrs': offline('elrs'), 'offline_ass': offline('ass')}
        out = {'elrs': finish(elrs), 'ass': finish(ass), **refs}
    finally:
        kill_if_running(elrs, ass)
    with open(tmp / 'elrs.json') as f:
        out['elrs_file'] = json.load(f)
    out['ts'] = read_csv(tmp / 'elrs.csv')
    return out


def test_full_cycle_tracks_inside_the_driver_tolerance(full):
    s, ts = full['elrs'], full['ts']
    assert s['steps'] == 13690 and s['faults'] == []
    assert len(ts['time_s']) == s['steps']
    t, v, v_ref = ts['time_s'], ts['speed_mps'], ts['speed_reference_mps']
    ok = within_driver_tolerance(t, v, v_ref)
    rms = float(np.sqrt(np.mean((v - v_ref) ** 2)))
    print(f'\nspeed tracking over the halved UDDS: RMS {rms:.5f} m/s, max {np.max(np.abs(v - v_ref)):.5f} m/s, '
          f'summary RMS {s["tracking_rms_error_mps"]:.5f} m/s; {int(np.sum(~ok))} samples outside +-2 mph/+-1 s')
    assert ok.all(), f'outside the tolerance at t = {t[~ok][:10]}'
    assert rms < MPH_2
    assert s['tracking_rms_error_mps'] == pytest.approx(
        float(np.sqrt(np.mean(ts['tracking_error_mps'] ** 2))), rel=1e-6)


def test_full_cycle_energy_balance_closes(full):
    for name in ('elrs', 'ass'):
        e = full[name]['energy_j']
        assert e['battery_chemical'] == pytest.approx(e['wheel_work'] + e['total_loss'], rel=1e-6), name
        assert abs(full[name]['balance_residual_j']) <= 1e-6 * e['battery_chemical'], name


def test_full_cycle_loss_matches_the_offline_engine(full):
    for name in ('elrs', 'ass'):
        graph = full[name]['energy_j']['total_loss']
        engine = full[f'offline_{name}'].energy_j['total_loss']
        print(f'\n{name}: graph total loss {graph / 1e3:.2f} kJ, offline engine {engine / 1e3:.2f} kJ '
              f'({100 * (graph / engine - 1):+.3f} %)')
        assert graph == pytest.approx(engine, rel=0.02), name


def test_full_cycle_elrs_loses_less_than_ass(full):
    elrs, ass = full['elrs']['energy_j']['total_loss'], full['ass']['energy_j']['total_loss']
    print(f'\nELRS {elrs / 1e3:.2f} kJ vs ASS {ass / 1e3:.2f} kJ ({100 * (1 - elrs / ass):.2f} % less)')
    assert elrs < ass


def test_full_cycle_graph_equals_the_closed_loop(full):
    assert_same(full['elrs'], full['sim'])
    assert_same(full['elrs_file'], full['elrs'], rel=0.0)   # --summary-json is what was printed


# ---------------------------------------------------------------------------------- 2./3. short runs
@pytest.fixture(scope='module')
def short(domains):
    from ev_bringup.graph import GraphOptions, run_composed, run_processes
    domains.set(domains.next_id())
    a = run_composed(GraphOptions(max_steps=SHORT_STEPS), progress=False, timeout_s=120)
    domains.set(domains.next_id())
    b = run_composed(GraphOptions(max_steps=SHORT_STEPS), progress=False, timeout_s=120)
    domains.set(domains.next_id())
    p = run_processes(GraphOptions(max_steps=SHORT_STEPS), progress=False, timeout_s=180)
    domains.set(domains.next_id())
    d = run_composed(GraphOptions(max_steps=SHORT_STEPS, intra_process=False), progress=False, timeout_s=180)
    return a, b, p, d


@pytest.fixture(scope='module')
def realtime(domains):
    """Realtime runs of the short cycle: composed at 100x real time (a 1 ms tick, shorter than the
    in-process queue takes to deliver some steps), and --processes at 10000x, far faster than the
    graph goes, with the player holding the reference whenever the graph is 20 steps behind."""
    from ev_bringup.graph import GraphOptions, run_composed, run_processes
    domains.set(domains.next_id())
    fast = run_composed(GraphOptions(max_steps=SHORT_STEPS, mode='realtime', realtime_factor=100.0),
                        progress=False, timeout_s=180)
    domains.set(domains.next_id())
    # (the lockstep 5 s plant timeout: this is about the holds, a motor late on a loaded machine
    # must not change the numbers)
    held = run_processes(GraphOptions(max_steps=SHORT_STEPS, mode='realtime', realtime_factor=1e4,
                                      extra={'cycle_player': {'max_lead_steps': 20},
                                             'vehicle_sim': {'motor_timeout_s': 5.0}}), progress=False, timeout_s=300)
    return {'fast': fast, 'held': held}


@pytest.mark.parametrize('key', ['fast', 'held'])
def test_realtime_runs_equal_lockstep(short, realtime, key):
    """Realtime gives the numbers of lockstep bit for bit, however far the graph falls behind the
    clock: every step arrives once (a realtime tick used to refill the reference the in-process
    queue still held: the graph saw step 2 twice, never step 1, and stalled) and a graph too far
    behind is waited for, not run past."""
    a, r = short[0], realtime[key]
    assert r['steps'] == SHORT_STEPS and r['complete'] is True
    assert r['energy_j'] == a['energy_j']
    assert r['per_motor_energy_j'] == a['per_motor_energy_j']
    assert {k: r[k] for k in SCALARS} == {k: a[k] for k in SCALARS}
    pl = r['player']
    print(f"\nrealtime {key}: {pl['realtime_factor']:.0f}x achieved, overruns {pl['overruns']}, "
          f"holds {pl['holds']} ({pl['held_s']:.3f} s)")
    if key == 'held':
        assert pl['holds'] > 0 and pl['held_s'] > 0.0


def test_composed_runs_are_deterministic(short):
    a, b, _, _ = short
    assert a['steps'] == SHORT_STEPS
    assert a['energy_j'] == b['energy_j']
    assert a['per_motor_energy_j'] == b['per_motor_energy_j']
    assert {k: a[k] for k in SCALARS} == {k: b[k] for k in SCALARS}


def test_processes_mode_equals_composed(short):
    a, _, p, _ = short
    assert p['steps'] == SHORT_STEPS and p['duration_s'] == pytest.approx(300.0, rel=1e-9)
    assert_same(p, a)
    assert p['player']['steps'] == SHORT_STEPS


def test_intra_process_delivery_equals_dds_delivery(short):
    """Composed with in-process delivery (the default) and through DDS (--no-intra-process):
    the same numbers, bit for bit (same handlers, same order of arithmetic)."""
    a, _, _, d = short
    assert d['steps'] == SHORT_STEPS
    assert d['energy_j'] == a['energy_j']
    assert d['per_motor_energy_j'] == a['per_motor_energy_j']
    assert {k: d[k] for k in SCALARS} == {k: a[k] for k in SCALARS}


# ---------------------------------------------------------------------------------- 5. namespaces
def test_two_namespaced_graphs_in_one_domain_do_not_cross_talk(domains):
    env = domains.set(domains.next_id())
    a = ev_run(env, '--namespace', '/car_a', '--strategy', 'elrs', '--max-steps', str(NS_STEPS))
    b = ev_run(env, '--namespace', '/car_b', '--strategy', 'ass', '--max-steps', str(NS_STEPS))
    try:
        solo = {'elrs': simulate('elrs', NS_STEPS), 'ass': simulate('ass', NS_STEPS)}
        ra, rb = finish(a, 300), finish(b, 300)
    finally:
        kill_if_running(a, b)
    assert (ra['strategy'], rb['strategy']) == ('elrs', 'ass')
    assert ra['steps'] == rb['steps'] == NS_STEPS
    assert_same(ra, solo['elrs'])
    assert_same(rb, solo['ass'])
    assert ra['energy_j']['total_loss'] != rb['energy_j']['total_loss']


# ---------------------------------------------------------------------------------- 4./6. one node
def _graph_has_publisher(topic: str, domain_id: int, expect_node: str, within_s=60.0):
    """An rclpy node of this process (in ``domain_id``) sees ``expect_node`` publish ``topic``."""
    import rclpy
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    node = rclpy.create_node('graph_probe', context=ctx)
    try:
        def seen():
            names = [n for n, ns in node.get_node_names_and_namespaces()]
            pubs = [i.node_name for i in node.get_publishers_info_by_topic(topic)]
            return expect_node in names and node.count_publishers(topic) >= 1 and expect_node in pubs
        wait_for(seen, within_s, f'{expect_node} publishing {topic}')
        return node.count_publishers(topic)
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def _check_node(cmd, env, domain_id, wheel):
    p = subprocess.Popen(cmd, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True)
    try:
        for topic in (f'/motors/{wheel}/state', f'/motors/{wheel}/joint_state'):
            assert _graph_has_publisher(topic, domain_id, 'motor_sim') >= 1, topic
        assert p.poll() is None
        took, code = stop_with_sigint(p)
        print(f'\n{os.path.basename(cmd[0])}: exit code {code} {took:.2f} s after SIGINT')
        assert code == 0, p.stdout.read()
    finally:
        kill_if_running(p)


def test_colcon_installed_motor_sim_runs_like_ros2_run(colcon_install, domains):
    install = Path(colcon_install)
    exe = install / 'ev_motor_sim' / 'lib' / 'ev_motor_sim' / 'motor_sim'
    assert exe.is_file() and os.access(exe, os.X_OK)
    prefixes = sorted(str(p) for p in install.iterdir() if (p / 'share' / 'ament_index').is_dir())
    site = sorted(str(p) for p in install.glob('*/lib/python*/site-packages'))
    d = domains.next_id()
    env = dict(domains.set(d), AMENT_PREFIX_PATH=os.pathsep.join(prefixes + [str(VENV)]),
               PYTHONPATH=os.pathsep.join(site), **{k: domains.loopback[k] for k in ('ROS_LOCALHOST_ONLY',
                                                                             'ROS_AUTOMATIC_DISCOVERY_RANGE')})
    # as a sourced setup would: the node's package and its dependencies come from the install space
    r = subprocess.run([sys.executable, '-c', 'import ev_motor_sim, ev_core, ev_msgs_py as m; '
                        'print(ev_motor_sim.__file__); print(ev_core.__file__); print(m.__file__)'],
                       env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert all(Path(f).is_relative_to(install) for f in r.stdout.split()), r.stdout
    _check_node([str(exe), '--ros-args', '-p', 'wheel:=rl'], env, d, 'rl')


def test_ev_node_starts_motor_sim_and_sigint_stops_it(domains):
    d = domains.next_id()
    env = domains.set(d)
    _check_node([EV, 'node', 'ev_motor_sim', 'motor_sim', '--ros-args', '-p', 'wheel:=fl'], env, d, 'fl')
