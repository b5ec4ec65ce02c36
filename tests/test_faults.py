"""Faults on the real graph (issue 6): a motor process killed mid-cycle is survived; the loss
accountant killed with SIGKILL loses at most its last sim second and resumes from its checkpoint;
SIGINT/SIGTERM to `ev run` stop everything within 5 s with complete, readable outputs; ten cycles
back to back give identical per-cycle losses with bounded memory.

Progress is followed by polling files the graph writes (the accountant's CSV is flushed every sim
second) or a clock subscriber; never by sleeping a guessed time.
"""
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
from ev_test_support import child_pid, csv_rows, kill_if_running, sim_time_in_csv, wait_for

VENV = Path(sys.executable).parent.parent
EV = str(VENV / 'bin' / 'ev')
MPH_2 = 2 * 0.44704


def ev_run(env, *args, **kw):
    return subprocess.Popen([EV, 'run', '--json', '--timeout', '400', *args], env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, **kw)


def finish(p, timeout=500):
    out, err = p.communicate(timeout=timeout)
    assert p.returncode == 0, err[-3000:]
    return json.loads(out), err


def healthy(max_steps):
    from ev_core.closed_loop import simulate
    from ev_core.cycles import load_cycle
    from ev_core.params import load_battery, load_inverter, load_motor, load_vehicle
    return simulate(load_cycle('udds').scaled(0.5), load_vehicle(), load_battery(), load_motor('pmsm1'),
                    load_motor('pmsm2'), load_inverter(), 'elrs', 0.1, max_steps=max_steps)[0]


# ------------------------------------------------------------------------ motor failure
@pytest.fixture(scope='module')
def motor_killed(tmp_path_factory, domains):
    """rl's process SIGKILLed at 120 s of a 2500-step --processes run. (Its re-admission when it
    is started again is tested on the VCU and plant handlers (test_handlers): a live restart
    rejoined after 2-6 s of wall time in most runs, but in 2 of the last 2 fresh-clone suite runs
    not within 35 s, cause not found.)"""
    tmp = tmp_path_factory.mktemp('motor_fail')
    steps, kill_after_s = 2500, 120.0
    p = ev_run(domains.set(domains.next_id()), '--processes', '--max-steps', str(steps),
               '--timeseries-csv', str(tmp / 'ts.csv'), '-p', 'vehicle_sim:motor_timeout_s:=0.3')
    try:
        wait_for(lambda: sim_time_in_csv(tmp / 'ts.csv') >= kill_after_s, 200, f'sim time {kill_after_s} s', p)
        t_kill = sim_time_in_csv(tmp / 'ts.csv')
        os.kill(child_pid(p.pid, 'motor_rl'), signal.SIGKILL)
        summary, err = finish(p)
    finally:
        kill_if_running(p)
    head, rows = csv_rows(tmp / 'ts.csv')
    ts = {h: np.array([float(r[i]) for r in rows]) for i, h in enumerate(head)}
    return {'summary': summary, 'stderr': err, 't_kill': t_kill, 'ts': ts, 'steps': steps,
            'healthy': healthy(steps)}


def test_a_killed_motor_is_survived_and_recorded(motor_killed):
    s, ts = motor_killed['summary'], motor_killed['ts']
    assert s['steps'] == motor_killed['steps'] and s['complete'] is True
    assert "node 'motor_rl' exited" in motor_killed['stderr']
    failed = [f for f in s['faults'] if f['component'] == 'rl' and f['fault'] == 'failed']
    assert len(failed) == 1, s['faults']
    t_fail = failed[0]['time_s']
    # the first step the plant went on without rl (a 'timed out' fault) came after the kill was
    # sent (t_kill: the flushed CSV's end then; the graph may be ahead of it); three consecutive
    # silent steps (motor_stale_steps) and rl is failed from the next step. (Not rl's DC power:
    # it is 0 for a live motor too while the car stands, and the car stops at 125 s.)
    silent = sorted(f['time_s'] for f in s['faults'] if f['component'] == 'rl' and f['fault'] == 'timed out')
    t_first = silent[0]
    assert t_first >= motor_killed['t_kill'] - 1e-9
    assert silent[:3] == pytest.approx([t_first, t_first + 0.1, t_first + 0.2], abs=1e-6), silent
    # (+1 step if the plant's timeout report of the third silent step reaches the VCU after the
    # state that starts the next step)
    assert t_first + 0.3 - 1e-6 <= t_fail <= t_first + 0.4 + 1e-6, (t_fail, silent)
    t = ts['time_s']
    after = t >= t_fail - 1e-9
    assert np.all(ts['rl_available'][after] == 0.0) and np.all(ts['rl_available'][~after] == 1.0)
    assert np.all(ts['rl_torque_nm'][after] <= 0.0)            # no drive, only open-circuit drag
    assert np.all(ts['rl_dc_power_w'][t >= t_first - 1e-9] == 0.0)
    assert not [f for f in s['faults'] if f['component'] == 'rl' and f['fault'] == 'recovered']
    print(f"\nmotor rl killed (CSV at {motor_killed['t_kill']:.1f} s), first silent step {t_first:.1f} s, "
          f"marked failed from step {t_fail:.1f} s")


def test_after_a_motor_failure_tracking_stays_in_tolerance_where_the_others_can(motor_killed):
    ts = motor_killed['ts']
    t, err, unmet = ts['time_s'], np.abs(ts['tracking_error_mps']), ts['unmet_nm']
    limited = unmet > 1e-9
    ok = (err <= MPH_2) | limited
    print(f'\nwith a failed motor: max tracking error {err.max():.3f} m/s, RMS {math.sqrt(np.mean(err ** 2)):.4f} m/s, '
          f'{int(limited.sum())} steps limit-bound')
    assert ok.all(), t[~ok][:10]


def test_a_motor_failure_costs_energy_and_the_balance_still_closes(motor_killed):
    s, h = motor_killed['summary'], motor_killed['healthy']
    e = s['energy_j']
    assert abs(s['balance_residual_j']) <= 1e-6 * e['battery_chemical']
    print(f"\n{motor_killed['steps']} steps: total loss {e['total_loss'] / 1e3:.2f} kJ with rl failed vs {h['energy_j']['total_loss'] / 1e3:.2f} kJ healthy "
          f"(+{100 * (e['total_loss'] / h['energy_j']['total_loss'] - 1):.2f} %)")
    assert e['total_loss'] > h['energy_j']['total_loss']


def test_ev_run_prints_the_faults_grouped_by_component_and_kind():
    from ev_core.report import fault_lines
    faults = [{'time_s': t, 'component': 'rl', 'fault': 'timed out'} for t in (122.7, 122.5, 122.6)]
    faults += [{'time_s': 122.8, 'component': 'rl', 'fault': 'failed'},
               {'time_s': 122.4, 'component': 'rl', 'fault': 'no state'},
               {'time_s': 226.6, 'component': 'rl', 'fault': 'recovered'}]
    assert fault_lines(faults) == ['rl no state at 122.40 s', 'rl timed out x3 (122.50-122.70 s)',
                                   'rl failed at 122.80 s', 'rl recovered at 226.60 s']
    assert fault_lines([]) == []


def test_realtime_motor_timeout_follows_the_step_period():
    """ev run --processes --mode realtime gives the plant 5 wall step periods to hear a motor,
    within [0.5, 5] s; -p vehicle_sim:motor_timeout_s overrides it; lockstep and composed keep
    the node's 5 s."""
    from ev_bringup.graph import GraphOptions, graph_spec

    def timeout(processes=True, **kw):
        plant = next(s for s in graph_spec(GraphOptions(**kw), processes) if s.name == 'vehicle_sim')
        return plant.params.get('motor_timeout_s')
    assert timeout() is None and timeout(False, mode='realtime') is None
    assert timeout(mode='realtime') == 0.5                                   # 10 Hz at 1x: 5 periods 0.5 s
    assert timeout(mode='realtime', dt_s=0.5) == 2.5
    assert timeout(mode='realtime', dt_s=2.0) == 5.0
    assert timeout(mode='realtime', realtime_factor=10.0) == 0.5
    assert timeout(mode='realtime', extra={'vehicle_sim': {'motor_timeout_s': 30.0}}) == 30.0


def test_realtime_graph_keeps_up_after_a_motor_is_killed(tmp_path, domains):
    """10x real time, --processes, rl killed at 20 s: the graph marks it failed after three
    0.5 s timeouts and finishes the run. (With the lockstep 5 s timeout it stalled 15 s, 1500 steps
    behind the player, and a graph more than 1000 steps behind stops.)"""
    ts_path = tmp_path / 'ts.csv'
    p = ev_run(domains.set(domains.next_id()), '--processes', '--mode', 'realtime', '--realtime-factor', '10',
               '--max-steps', '1000', '--timeseries-csv', str(ts_path))
    try:
        wait_for(lambda: sim_time_in_csv(ts_path) >= 20.0, 200, 'sim time 20 s', p)
        os.kill(child_pid(p.pid, 'motor_rl'), signal.SIGKILL)
        s, err = finish(p)
    finally:
        kill_if_running(p)
    assert s['steps'] == 1000 and s['complete'] is True, err[-2000:]
    rl = [f for f in s['faults'] if f['component'] == 'rl']
    assert [f['fault'] for f in rl].count('failed') == 1, rl
    print(f"\nrealtime 10x, rl killed at 20 s: faults {rl}")


# ------------------------------------------------------------------------ accountant crash
def test_sigkilled_accountant_loses_at_most_a_second_and_resumes(tmp_path, domains):
    env = domains.set(domains.next_id())
    summary_path, ts_path = tmp_path / 'summary.json', tmp_path / 'ts.csv'
    ckpt = Path(str(summary_path) + '.checkpoint.json')
    # (a generous motor timeout: the restart takes CPU from the graph, and a motor only late must
    # not count as silent here)
    p = ev_run(env, '--processes', '--mode', 'realtime', '--realtime-factor', '10', '--max-steps', '1200',
               '--summary-json', str(summary_path), '--timeseries-csv', str(ts_path),
               '-p', 'vehicle_sim:motor_timeout_s:=30.0')
    from ev_msgs_py import contract as C
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('test_watch', context=ctx)
    latest = {'ns': -1}       # the last step the accountant's input (vcu/status) reached
    node.create_subscription(JointState, C.VCU_STATUS,
                             lambda m: latest.update(ns=m.header.stamp.sec * 10**9 + m.header.stamp.nanosec),
                             QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    try:
        def at(sim_s):
            ex.spin_once(timeout_sec=0.05)
            return latest['ns'] >= sim_s * 1e9
        wait_for(lambda: at(40.0), 200, 'sim time 40 s', p)
        os.kill(child_pid(p.pid, 'loss_accountant'), signal.SIGKILL)
        t_kill = latest['ns'] / 1e9
        with open(ckpt) as f:
            state = json.load(f)
        t_ckpt = state['last_end_ns'] / 1e9
        _, rows = csv_rows(ts_path)
        summary, err = finish(p)
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        kill_if_running(p)
    print(f'\naccountant killed at sim {t_kill:.2f} s; its checkpoint reached {t_ckpt:.2f} s; CSV rows {len(rows)}')
    # the incremental record lost at most the last sim second; t_kill is the newest status the
    # test saw, which the accountant may not have processed yet (allow 0.5 s of lag behind it)
    assert t_kill - 1.0 - 0.5 - 1e-9 <= t_ckpt <= t_kill + 0.1 + 1e-9
    assert len(rows) >= state['csv_rows'] and float(rows[state['csv_rows'] - 1][0]) == pytest.approx(t_ckpt - 0.1)
    assert 'restarting it from its checkpoint' in err
    kinds = [(f['component'], f['fault']) for f in summary['faults']]
    assert kinds == [('accountant', 'restarted')], summary['faults']
    # the restarted accountant resumes from the checkpoint and, as the step topics keep a history
    # for late-joining readers (contract.STEP_HISTORY), gets every step since: nothing is lost
    head, rows = csv_rows(ts_path)
    t = np.array([float(r[0]) for r in rows])
    assert len(t) == 1200 and np.allclose(np.diff(t), 0.1) and t[0] == 0.0
    assert summary['complete'] is True and summary['sim_end_s'] == pytest.approx(120.0)
    h = healthy(1200)
    for k, v in h['energy_j'].items():
        assert summary['energy_j'][k] == pytest.approx(v, rel=1e-9, abs=1e-9), k
    assert summary['steps'] == 1200


# ------------------------------------------------------------------------ soak
def test_ten_cycles_back_to_back_give_identical_losses_in_bounded_memory(domains):
    """Ten halved UDDS in one composed graph: every cycle loses the same energy to 1e-9, and the
    process's resident memory grows < 10 % from the end of cycle 2 to the end of cycle 10."""
    p = ev_run(domains.set(domains.next_id()), '--loops', '10', '--timeout', '1500')
    summary, _ = finish(p, timeout=1600)
    loops = summary['loops']
    assert [lp['loop'] for lp in loops] == list(range(10)) and all(lp['steps'] == 13690 for lp in loops)
    first = loops[0]['energy_j']
    for lp in loops[1:]:
        for k, v in first.items():
            assert lp['energy_j'][k] == pytest.approx(v, rel=1e-9, abs=1e-6), (lp['loop'], k)
    rss = [lp['rss_mb'] for lp in loops]
    growth = rss[9] / rss[1] - 1.0
    print(f"\n10 loops: total loss per loop {first['total_loss'] / 1e3:.3f} kJ (spread "
          f"{max(lp['energy_j']['total_loss'] for lp in loops) - min(lp['energy_j']['total_loss'] for lp in loops):.2e} J); "
          f"RSS {', '.join(f'{r:.0f}' for r in rss)} MB; growth cycle 2 -> 10 {100 * growth:+.2f} %")
    assert growth < 0.10


# ------------------------------------------------------------------------ clean shutdown
@pytest.mark.parametrize('processes', [False, True], ids=['composed', 'processes'])
@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_a_signal_to_ev_run_stops_everything_within_5_s_and_keeps_the_results(tmp_path, domains, sig, processes):
    summary_path, ts_path = tmp_path / 'summary.json', tmp_path / 'ts.csv'
    args = ['--mode', 'realtime', '--realtime-factor', '10', '--summary-json', str(summary_path),
            '--timeseries-csv', str(ts_path)] + (['--processes'] if processes else [])
    p = ev_run(domains.set(domains.next_id()), *args)
    try:
        wait_for(lambda: sim_time_in_csv(ts_path) >= 5.0, 200, 'sim time 5 s', p)
        t0 = time.monotonic()
        p.send_signal(sig)
        p.wait(timeout=10)
        took = time.monotonic() - t0
    finally:
        kill_if_running(p)
    err = p.stderr.read()
    assert took < 5.0 and p.returncode == 130, (took, p.returncode, err[-1500:])
    children = [d for d in os.listdir('/proc') if d.isdigit() and _ppid(d) == p.pid]
    assert children == []
    with open(summary_path) as f:
        s = json.load(f)
    assert s['complete'] is False and s['steps'] > 50
    head, rows = csv_rows(ts_path)
    assert len(rows) == s['steps'] and float(rows[-1][0]) == pytest.approx(s['sim_end_s'] - 0.1)
    print(f'\n{signal.Signals(sig).name} ({"processes" if processes else "composed"}): exit 130 after {took:.2f} s; '
          f'partial summary at {s["sim_end_s"]:.1f} s, {len(rows)} CSV rows')


def _ppid(pid: str) -> int:
    try:
        with open(f'/proc/{pid}/stat') as f:
            return int(f.read().rsplit(')', 1)[1].split()[1])
    except (OSError, ValueError, IndexError):
        return -1
