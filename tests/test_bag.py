"""rosbag2 recording of whole cycles (issue 5, recording part): `ev run --record` over the full
halved UDDS (every step's message in the bag, opens with rosbags AnyReader and the mcap reader,
`ev bag report` == the accountant), replay of the recorded reference (`--cycle bag:DIR`)
reproduces the run, sqlite3 storage, the standalone `ev bag record`, and SIGINT/SIGTERM to
`ev run --record` in both process models leave a closed bag.

Every graph run is an `ev` subprocess in its own ROS domain; the expensive ones run once per module.
"""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from ev_test_support import child_pid, csv_rows, kill_if_running, sim_time_in_csv, wait_for
import yaml

VENV = Path(sys.executable).parent.parent
EV = str(VENV / 'bin' / 'ev')
STEPS = 13690                   # halved UDDS at 0.1 s: 1369 s of schedule
SHORT = 500
WHEELS = ('fl', 'fr', 'rl', 'rr')
# one message per step k (stamp t_k, or t_k+1 for the battery: the plant's state after step k)
PER_STEP = ['clock', 'reference', 'vcu/command', 'vcu/status', 'battery'] + \
    [f'motors/{w}/{k}' for w in WHEELS for k in ('state', 'joint_state')]
# the plant publishes its initial state (t_0) when step 0 arrives, then one per step (t_1..t_n)
PER_STEP_PLUS_INITIAL = ['odom', 'joint_states']
ENERGY_REL = 1e-9


def ev(env, *args, timeout=600):
    return subprocess.run([EV, *args], env=env, capture_output=True, text=True, timeout=timeout,
                          stdin=subprocess.DEVNULL)


def ev_json(env, *args, timeout=600):
    r = ev(env, *args, timeout=timeout)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout)


def counts(bag) -> dict[str, int]:
    from ev_msgs_py.bag import open_bag
    with open_bag(bag) as reader:
        return {c.topic.lstrip('/'): c.msgcount for c in reader.connections}


def assert_energy_equal(a: dict, b: dict, rel=ENERGY_REL):
    assert a['steps'] == b['steps']
    assert set(a['energy_j']) == set(b['energy_j'])
    for k, v in a['energy_j'].items():
        assert v == pytest.approx(b['energy_j'][k], rel=rel, abs=1e-9), k
    for m, e in a['per_motor_energy_j'].items():
        for k, v in e.items():
            assert v == pytest.approx(b['per_motor_energy_j'][m][k], rel=rel, abs=1e-9), (m, k)
    for k in ('duration_s', 'distance_m', 'mean_beta', 'tracking_rms_error_mps', 'tracking_max_error_mps',
              'traction_shortfall_energy_j', 'time_over_voltage_limit_s', 'balance_residual_j'):
        assert a[k] == pytest.approx(b[k], rel=rel, abs=1e-9), k


# ---------------------------------------------------------------------------------- full cycle
@pytest.fixture(scope='module')
def full(tmp_path_factory, domains):
    """Full halved UDDS recorded (composed, default options) and, meanwhile in another domain, a
    short sqlite3 recording; then the recorded reference replayed through the graph."""
    tmp = tmp_path_factory.mktemp('bag')
    bag, short_bag = tmp / 'udds_bag', tmp / 'short_bag'
    env_a = domains.set(domains.next_id())
    rec = subprocess.Popen([EV, 'run', '--json', '--timeout', '500', '--record', str(bag)], env=env_a, text=True,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL)
    try:
        env_b = domains.set(domains.next_id())
        short = ev_json(env_b, 'run', '--json', '--max-steps', str(SHORT), '--storage', 'sqlite3',
                        '--record', str(short_bag))
        out, err = rec.communicate(timeout=600)
        assert rec.returncode == 0, err[-3000:]
    finally:
        kill_if_running(rec)
    summary = json.loads(out)
    env_c = domains.set(domains.next_id())
    replay = ev_json(env_c, 'run', '--json', '--timeout', '500', '--cycle', f'bag:{bag}')
    return {'bag': bag, 'summary': summary, 'replay': replay, 'short_bag': short_bag, 'short': short,
            'env': env_c}


def test_full_recording_holds_every_step_message(full):
    s = full['summary']
    assert s['steps'] == STEPS and s['faults'] == []
    c = counts(full['bag'])
    for t in PER_STEP:
        assert c[t] == STEPS, t
    for t in PER_STEP_PLUS_INITIAL:
        assert c[t] == STEPS + 1, t
    assert c['cycle/event'] == 1
    # a running summary each sim second (1 .. 1369 s) and the final one (same stamp as the last)
    assert c['loss/summary'] == 1369 + 1
    meta = yaml.safe_load((full['bag'] / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['storage_identifier'] == 'mcap' and meta['version'] == 9
    assert meta['message_count'] == sum(c.values())
    assert meta['duration']['nanoseconds'] == STEPS * 100_000_000     # sim time t_0 .. t_n
    print(f"\nfull halved UDDS bag: {meta['message_count']} messages, "
          f"{sum(f.stat().st_size for f in full['bag'].iterdir()) / 2**20:.1f} MiB, {len(c)} topics")


def test_metadata_has_types_type_hashes_and_offered_qos(full):
    from rosbags.typesys import Stores, get_typestore
    from ev_bringup.recorder import GRAPH_TOPICS
    ts = get_typestore(Stores.ROS2_JAZZY)
    meta = yaml.safe_load((full['bag'] / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    topics = {t['topic_metadata']['name'].lstrip('/'): t['topic_metadata'] for t in meta['topics_with_message_count']}
    assert set(PER_STEP + PER_STEP_PLUS_INITIAL + ['cycle/event', 'loss/summary']) <= set(topics)
    for name, tm in topics.items():
        assert tm['type'] == GRAPH_TOPICS[name], name
        assert tm['serialization_format'] == 'cdr'
        assert tm['type_description_hash'] == ts.hash_rihs01(tm['type']), name   # = rclpy's endpoint hash
        q = tm['offered_qos_profiles']
        assert len(q) == (8 if name == 'diagnostics' else 1), name   # one publisher per topic; diagnostics: every node
        assert q[0]['reliability'] == 'reliable', name
        # step topics keep a history for late-matched readers (contract.STEP_QOS); clock and
        # diagnostics are volatile as ROS publishes them
        want = 'volatile' if name in ('clock', 'diagnostics') else 'transient_local'
        assert q[0]['durability'] == want, name


def test_bag_opens_with_anyreader_and_every_message_deserialises(full):
    from ev_msgs_py.bag import open_bag
    n, per = 0, {}
    with open_bag(full['bag']) as reader:
        for conn, t, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            stamp = msg.clock if conn.msgtype == 'rosgraph_msgs/msg/Clock' else (
                msg if conn.msgtype == 'std_msgs/msg/Header' else msg.header).stamp
            assert t == stamp.sec * 10**9 + stamp.nanosec          # stored at its sim-time stamp
            per[conn.topic] = per.get(conn.topic, 0) + 1
            n += 1
        assert n == reader.message_count
    assert {k.lstrip('/'): v for k, v in per.items()} == counts(full['bag'])


def test_bag_opens_with_the_mcap_reader(full):
    from mcap.reader import make_reader
    files = list(full['bag'].glob('*.mcap'))
    assert len(files) == 1
    with open(files[0], 'rb') as f:
        r = make_reader(f)
        summary = r.get_summary()
        assert {s.encoding for s in summary.schemas.values()} == {'ros2msg'}
        assert {c.message_encoding for c in summary.channels.values()} == {'cdr'}
        per, last = {}, {}
        for schema, ch, m in r.iter_messages():
            per[ch.topic] = per.get(ch.topic, 0) + 1
            if ch.topic == '/reference':
                assert m.log_time > last.get(ch.topic, -1)       # one message per step, in order
                last[ch.topic] = m.log_time
    assert {k.lstrip('/'): v for k, v in per.items()} == counts(full['bag'])
    assert summary.statistics.message_count == sum(per.values())


def test_bag_report_equals_the_accountants_final_summary(full, tmp_path):
    env = full['env']
    rep = ev_json(env, 'bag', 'report', str(full['bag']), '--json')
    s = {k: v for k, v in full['summary'].items() if k not in ('player', 'bag')}
    assert set(rep) == set(s)
    assert_energy_equal(rep, s)
    assert rep['complete'] is True and len(rep['loops']) == len(s['loops']) == 1
    for a, b in zip(rep['loops'], s['loops']):
        assert (a['loop'], a['steps'], a['start_s'], a['end_s']) == (b['loop'], b['steps'], b['start_s'], b['end_s'])
        for k, v in a['energy_j'].items():
            assert v == pytest.approx(b['energy_j'][k], rel=ENERGY_REL, abs=1e-9), k
    assert (rep['strategy'], rep['cycle'], rep['sim_end_s']) == ('elrs', 'udds', pytest.approx(1369.0))
    from ev_core.report import loss_table
    text = ev(env, 'bag', 'report', str(full['bag']))
    assert text.returncode == 0, text.stderr
    assert loss_table([s], ['elrs']) in text.stdout       # the same table as `ev run`


def test_bag_report_of_a_run_with_a_failed_motor_equals_the_accountant(domains, tmp_path):
    """--processes, recorded, rl SIGKILLed at 40 s: the bag has no state of rl from then on; the
    report adds its failed-drive state (open-circuit drag) for the silent and the failed steps as
    the accountant did, and gets the same energies."""
    env = domains.set(domains.next_id())
    bag, ts = tmp_path / 'bag', tmp_path / 'ts.csv'
    p = subprocess.Popen([EV, 'run', '--json', '--timeout', '400', '--processes', '--max-steps', '1200',
                          '--record', str(bag), '--timeseries-csv', str(ts), '-p', 'vehicle_sim:motor_timeout_s:=0.3'],
                         env=env, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL)
    try:
        wait_for(lambda: sim_time_in_csv(ts) >= 40.0, 200, 'sim time 40 s', p)
        os.kill(child_pid(p.pid, 'motor_rl'), signal.SIGKILL)
        out, err = p.communicate(timeout=400)
    finally:
        kill_if_running(p)
    assert p.returncode == 0, err[-3000:]
    s = json.loads(out)
    faults = [f['fault'] for f in s['faults'] if f['component'] == 'rl']
    assert 'failed' in faults and 'timed out' in faults, s['faults']
    c = counts(bag)
    assert c['motors/rl/state'] < c['motors/rr/state'] == 1200
    rep = ev_json(env, 'bag', 'report', str(bag), '--json')
    assert 'incomplete_steps' not in rep
    acc = {k: v for k, v in s.items() if k not in ('player', 'bag')}
    # A reliable writer SIGKILLed mid-delivery can reach one reader and not another: rl's last
    # state may be in the accountant's record and not in the bag, or the other way round. Find
    # the steps where the two sources of rl's DC power disagree (the CSV has the accountant's).
    from ev_msgs_py.bag import open_bag
    bag_dc = {}
    with open_bag(bag) as reader:
        for x, _, raw in reader.messages(connections=[x for x in reader.connections
                                                      if x.topic.lstrip('/') == 'motors/rl/state']):
            m = reader.deserialize(raw, x.msgtype)
            bag_dc[round(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, 1)] = m.position[list(m.name).index('dc_power_w')]
    head, rows = csv_rows(ts)
    t_i, dc_i, av_i = head.index('time_s'), head.index('rl_dc_power_w'), head.index('rl_available')
    lost = [round(float(r[t_i]), 1) for r in rows    # (a step without rl's state counts it failed: DC 0)
            if float(r[av_i]) == 1.0 and float(r[dc_i]) != bag_dc.get(round(float(r[t_i]), 1), 0.0)]
    assert len(lost) <= 1 and all(abs(t - max(bag_dc)) <= 0.1 + 1e-9 for t in lost), (lost, max(bag_dc))
    if not lost:
        assert_energy_equal(rep, acc)
    else:                # the other drives and every scalar still agree exactly
        assert rep['steps'] == acc['steps']
        for w in ('fl', 'fr', 'rr'):
            for k, v in rep['per_motor_energy_j'][w].items():
                assert v == pytest.approx(acc['per_motor_energy_j'][w][k], rel=ENERGY_REL, abs=1e-9), (w, k)
        for k in ('duration_s', 'distance_m', 'tracking_rms_error_mps', 'tracking_max_error_mps'):
            assert rep[k] == pytest.approx(acc[k], rel=ENERGY_REL, abs=1e-9), k
    print(f"\nrl states in the bag: {c['motors/rl/state']} of 1200; steps where the bag and the accountant "
          f"had different rl states (the SIGKILL race): {lost}; total loss report {rep['energy_j']['total_loss']:.3f} J, accountant "
          f"{acc['energy_j']['total_loss']:.3f} J")


def test_bag_info_lists_storage_duration_and_counts(full):
    env = full['env']
    info = ev_json(env, 'bag', 'info', str(full['bag']), '--json')
    assert info['storage'] == 'mcap' and info['duration_s'] == pytest.approx(1369.0)
    assert (info['start_ns'], info['end_ns']) == (0, STEPS * 100_000_000)
    by = {t['topic'].lstrip('/'): t for t in info['topics']}
    assert by['reference']['message_count'] == STEPS and by['reference']['type'] == 'sensor_msgs/msg/JointState'
    assert info['message_count'] == sum(t['message_count'] for t in info['topics'])
    text = ev(env, 'bag', 'info', str(full['bag']))
    assert 'Storage id:        mcap' in text.stdout and f'{STEPS} msgs' in text.stdout


def test_replaying_the_recorded_reference_reproduces_the_run(full):
    a, b = full['replay'], full['summary']
    assert a['cycle'] == f"bag:{full['bag']}"
    assert_energy_equal(a, b)


def test_recorded_reference_is_the_played_cycle(full):
    from ev_core.closed_loop import reference_points
    from ev_core.cycles import load_cycle
    from ev_msgs_py.bag import recorded_reference
    import numpy as np
    rec = recorded_reference(f"bag:{full['bag']}")
    assert (rec.dt_s, rec.steps) == (0.1, STEPS)
    _, v, g, _ = reference_points(load_cycle('udds').scaled(0.5), 0.1)
    _, v2, g2, _ = reference_points(rec.cycle, rec.dt_s)
    assert np.array_equal(v, v2) and np.array_equal(g[:-1], g2[:-1])


def test_replay_refuses_bad_bags_and_another_step(full, tmp_path):
    env = full['env']
    r = ev(env, 'run', '--cycle', f"bag:{full['bag']}", '--dt', '0.05')
    assert r.returncode == 2 and 'recorded with a 0.1 s step' in r.stderr and '--dt 0.05' in r.stderr
    missing = tmp_path / 'nope'
    r = ev(env, 'run', '--cycle', f'bag:{missing}')
    assert r.returncode == 2 and f'{missing}: no such bag directory' in r.stderr
    (tmp_path / 'empty').mkdir()
    r = ev(env, 'run', '--cycle', f"bag:{tmp_path / 'empty'}")
    assert r.returncode == 2 and 'no metadata.yaml' in r.stderr
    r = ev(env, 'bag', 'report', str(tmp_path / 'empty'))
    assert r.returncode == 2 and str(tmp_path / 'empty') in r.stderr
    r = ev(env, 'run', '--record', str(full['bag']))
    assert r.returncode == 2 and 'exists already' in r.stderr
    r = ev(env, 'run', '--record', str(tmp_path / 'x'), '--topics', 'no/such')
    assert r.returncode == 2 and "unknown topic 'no/such'" in r.stderr


# ---------------------------------------------------------------------------------- sqlite3
def test_sqlite3_storage_records_and_reports(full):
    bag, s = full['short_bag'], full['short']
    assert s['steps'] == SHORT
    assert [p.suffix for p in bag.iterdir() if p.name != 'metadata.yaml'] == ['.db3']
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['storage_identifier'] == 'sqlite3'
    c = counts(bag)
    for t in PER_STEP:
        assert c[t] == SHORT, t
    for t in PER_STEP_PLUS_INITIAL:
        assert c[t] == SHORT + 1, t
    rep = ev_json(full['env'], 'bag', 'report', str(bag), '--json')
    assert_energy_equal(rep, s)


# ---------------------------------------------------------------------------------- standalone recorder
def test_standalone_bag_record_stops_at_cycle_end(domains, tmp_path):
    env = domains.set(domains.next_id())
    bag = tmp_path / 'standalone'
    rec = subprocess.Popen([EV, 'bag', 'record', str(bag), '--json'], env=env, text=True,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL)
    try:
        wait_for(lambda: bag.is_dir() or rec.poll() is not None, 60, 'the recorder to open its bag')
        run = ev_json(env, 'run', '--json', '--max-steps', '300')
        out, err = rec.communicate(timeout=60)            # ends by itself after cycle_end
    finally:
        kill_if_running(rec)
    assert rec.returncode == 0, err[-2000:]
    res = json.loads(out)
    assert res['interrupted'] is False
    from ev_msgs_py.bag import open_bag
    with open_bag(bag) as reader:
        conns = [c for c in reader.connections if c.topic == '/reference']
        steps = [reader.deserialize(raw, 'sensor_msgs/msg/JointState').position[5]
                 for _, _, raw in reader.messages(connections=conns)]
    # the player does not wait for a standalone recorder: every step from its first one on is in
    assert steps == [float(k) for k in range(int(steps[0]), 300)]
    assert res['message_count']['reference'] == len(steps) and res['message_count']['cycle/event'] == 1
    assert res['message_count']['loss/summary'] >= 1                 # the final summary (latched)
    assert run['steps'] == 300


# ---------------------------------------------------------------------------------- interrupts
class SimClock:
    """The graph's sim time, from a `clock` subscriber of this process in the test's domain."""

    def __init__(self, domain_id: int):
        import threading
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rosgraph_msgs.msg import Clock
        self.ns = -1
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain_id)
        self.node = rclpy.create_node('test_clock_probe', context=self.ctx)
        self.node.create_subscription(Clock, 'clock', self._on, 10)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.stop = threading.Event()
        self.t = threading.Thread(target=self._spin, daemon=True)
        self.t.start()

    def _on(self, msg):
        self.ns = msg.clock.sec * 10**9 + msg.clock.nanosec

    def _spin(self):
        while not self.stop.is_set():
            self.ex.spin_once(timeout_sec=0.05)

    def close(self):
        import rclpy
        self.stop.set()
        self.t.join(2)
        self.ex.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)


@pytest.mark.parametrize('processes', [False, True], ids=['composed', 'processes'])
@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_interrupted_recording_leaves_a_closed_bag(domains, tmp_path, sig, processes):
    d = domains.next_id()
    env = domains.set(d)
    bag = tmp_path / 'interrupted'
    cmd = [EV, 'run', '--mode', 'realtime', '--realtime-factor', '20', '--record', str(bag)]
    p = subprocess.Popen(cmd + (['--processes'] if processes else []), env=env, text=True,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL)
    clock = SimClock(d)
    try:
        wait_for(lambda: clock.ns >= 10 * 10**9 or p.poll() is not None, 120, 'sim time 10 s')
        assert p.poll() is None, p.stderr.read()[-2000:]
        p.send_signal(sig)
        t0 = time.monotonic()
        _, err = p.communicate(timeout=5.0)
        took = time.monotonic() - t0
    finally:
        clock.close()
        kill_if_running(p)
    print(f'\n{"processes" if processes else "composed"} {sig.name}: exit {p.returncode} after {took:.2f} s')
    assert p.returncode == 130 and took < 5.0
    assert f'interrupted by {sig.name} at sim time ' in err and f'bag {bag} closed' in err
    at = float(err.split('at sim time ')[1].split(' s')[0])
    assert 10.0 <= at < 1369.0
    assert (bag / 'metadata.yaml').is_file()
    c = counts(bag)
    from ev_msgs_py.bag import open_bag
    with open_bag(bag) as reader:
        n, ref_ns = 0, []
        for conn, _, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            n += msg is not None
            if conn.topic.lstrip('/') == 'reference':
                ref_ns.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
        assert n == reader.message_count == sum(c.values())
    # every step from 0 on, none missing, up to where the recorder had got (it can lag the player
    # by a few steps on a loaded machine: what was still in flight at the signal is not in)
    assert sorted(ref_ns) == [k * 100_000_000 for k in range(len(ref_ns))]
    assert len(ref_ns) >= 50 and len(ref_ns) * 0.1 <= at + 0.1 + 1e-9, (len(ref_ns), at)
