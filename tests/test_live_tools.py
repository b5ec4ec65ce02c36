"""Live tools against a running graph: `ev topics`, `ev echo`, `ev monitor` (in a pseudo-terminal,
read through a pyte terminal emulator), and that a monitor attached to a lockstep run does not
change its result.

One realtime graph (5x real time, namespace /live, its own domain) runs for the whole module; the
tools are started as subprocesses against it, as a user would.
"""
import json
import math
import os
import re
import signal
import subprocess
import sys
import termios
import time
from pathlib import Path

import pytest
from ev_test_support import wait_for
import yaml

VENV = Path(sys.executable).parent.parent
EV = str(VENV / 'bin' / 'ev')
NS = '/live'
LOCKSTEP_STEPS = 3000


def ev(env, *args, timeout=60) -> subprocess.CompletedProcess:
    r = subprocess.run([EV, *args], env=env, capture_output=True, text=True, timeout=timeout,
                       stdin=subprocess.DEVNULL)
    return r


def stop(p: subprocess.Popen):
    if p.poll() is None:
        p.kill()
        p.wait()


def docs(text: str) -> list:
    """The YAML documents of `ev echo` output (separated by ---)."""
    parts = [d for d in text.split('---\n') if d.strip()]
    return [yaml.safe_load(d) for d in parts]


@pytest.fixture(scope='module')
def live(domains):
    """A realtime graph (5x) in namespace /live of its own domain; the env to reach it. Ready once an
    in-process probe has discovered every contract topic and received a battery message from after
    the cycle's initial idle."""
    from ev_msgs_py.contract import TOPIC_TYPES
    d = domains.next_id()
    env = dict(domains.set(d), TERM='xterm')
    p = subprocess.Popen([EV, 'run', '--mode', 'realtime', '--realtime-factor', '5', '--timeout', '300',
                          '--namespace', NS, '--json'], env=env, text=True, stdin=subprocess.DEVNULL,
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        from ev_bringup.introspect import Probe
        with Probe('live_probe', domain_id=d) as probe:
            need = {f'{NS}/{t}' for t in TOPIC_TYPES}

            def ready():
                assert p.poll() is None, p.stderr.read()[-3000:]
                return need <= set(probe.topics())
            wait_for(ready, 60, 'the graph\'s topics')
            from sensor_msgs.msg import BatteryState
            got = []
            from ev_bringup.introspect import matching_qos
            probe.subscribe(f'{NS}/battery', BatteryState, matching_qos(probe.publisher_qos(f'{NS}/battery')),
                            got.append)

            def moving():     # past the 20 s idle at the start of the UDDS: losses and energy are > 0
                probe.spin_once(0.1)
                return got and got[-1].header.stamp.sec >= 25
            wait_for(moving, 90, 'a battery message stamped after 25 s of sim time', poll_s=0)
        yield env
    finally:
        stop(p)


# ---------------------------------------------------------------------------------- ev topics
def test_topics_lists_every_contract_topic_with_its_type(live):
    from ev_msgs_py.contract import TOPIC_TYPES
    r = ev(live, 'topics', '-t', '--namespace', NS, '--wait', '30', '--settle', '2')
    assert r.returncode == 0, r.stderr
    listed = {}
    for line in r.stdout.splitlines():
        m = re.fullmatch(r'(\S+) \[(.+)\]', line)
        assert m, line
        listed[m.group(1)] = m.group(2)
    print(f'\nev topics -t --namespace {NS}: {len(listed)} topics')
    for t, ty in TOPIC_TYPES.items():
        assert listed.get(f'{NS}/{t}') == ty, (t, listed.get(f'{NS}/{t}'))
    assert all(t.startswith(NS + '/') for t in listed), listed      # only the graph in that namespace
    # without -t: names only, sorted; -a adds the ROS infrastructure topics
    r2 = ev(live, 'topics', '--namespace', NS, '-a', '--wait', '30', '--settle', '2')
    names = r2.stdout.split()
    assert r2.returncode == 0 and names == sorted(names)
    assert set(listed) < set(names) and '/rosout' in names


def test_topics_in_an_empty_domain_says_so(live, domains):
    env = dict(live, ROS_DOMAIN_ID=str(domains.next_id()))
    r = ev(env, 'topics', '--wait', '0.5')
    assert r.returncode == 1 and 'no topics found' in r.stderr


# ---------------------------------------------------------------------------------- ev echo
def test_echo_once_prints_a_labelled_vector_as_yaml(live):
    from ev_msgs_py.contract import MOTOR_FIELDS
    r = ev(live, 'echo', 'motors/rl/state', '--once', '--namespace', NS)
    assert r.returncode == 0, r.stderr
    assert r.stdout.endswith('---\n') and r.stdout.count('---\n') == 1
    (msg,) = docs(r.stdout)
    assert list(msg) == ['header', 'name', 'position', 'velocity', 'effort']     # JointState field order
    assert msg['header']['frame_id'] == 'rl_wheel_joint'
    assert msg['header']['stamp']['sec'] >= 0 and 0 <= msg['header']['stamp']['nanosec'] < 10 ** 9
    assert msg['name'] == list(MOTOR_FIELDS)
    assert len(msg['position']) == len(MOTOR_FIELDS) and all(math.isfinite(v) for v in msg['position'])
    assert msg['velocity'] == [] and msg['effort'] == []
    # --labelled: label: value pairs of the same contract
    r = ev(live, 'echo', 'motors/rl/state', '--once', '--labelled', '--namespace', NS)
    (lab,) = docs(r.stdout)
    v = lab['values']
    assert list(v) == list(MOTOR_FIELDS)
    assert v['available'] == 1.0 and v['torque_limit_nm'] > 0 and v['speed_radps'] >= 0
    loss = sum(v[k] for k in ('pmsm_copper_w', 'pmsm_iron_w', 'pmsm_friction_w', 'inverter_conduction_w',
                              'inverter_dead_time_w', 'inverter_switching_w'))
    assert v['dc_power_w'] == pytest.approx(v['output_w'] + loss, rel=1e-6, abs=1e-6)   # power balance
    # a label as --field
    r = ev(live, 'echo', 'motors/rl/state', '--once', '--field', 'available', '--namespace', NS)
    assert docs(r.stdout) == [1.0]
    r = ev(live, 'echo', 'motors/rl/state', '--once', '--field', 'name[2]', '--namespace', NS)
    assert docs(r.stdout) == ['speed_radps']


def test_echo_field_selects_a_sub_field_of_odom(live):
    r = ev(live, 'echo', 'odom', '--once', '--field', 'twist.twist.linear.x', '--namespace', NS)
    assert r.returncode == 0, r.stderr
    (speed,) = docs(r.stdout)
    assert isinstance(speed, float) and 0.0 <= speed < 30.0      # halved UDDS: under 15 m/s
    r = ev(live, 'echo', f'{NS}/odom', '--count', '3', '--field', 'header.stamp')   # absolute name
    stamps = docs(r.stdout)
    assert len(stamps) == 3 and all(set(s) == {'sec', 'nanosec'} for s in stamps)
    t = [s['sec'] + 1e-9 * s['nanosec'] for s in stamps]
    assert t[0] < t[1] < t[2] and t[2] - t[0] == pytest.approx(0.2, abs=1e-6)  # consecutive 0.1 s steps
    r = ev(live, 'echo', 'odom', '--once', '--field', 'twist.nope', '--namespace', NS)
    assert r.returncode == 2 and "no field 'nope'" in r.stderr


def test_echo_once_on_a_step_topic_is_live_not_history(live):
    """Step topics keep a transient-local history for late-matched graph nodes; echo reads them
    volatile, so --once prints a message from now, not the oldest kept one."""
    from ev_bringup.introspect import contract_durability
    assert contract_durability(f'{NS}/odom') == contract_durability('/motors/fl/state') == 'volatile'
    assert contract_durability(f'{NS}/loss/summary') == contract_durability('/other/topic') == 'auto'
    r = ev(live, 'echo', 'clock', '--once', '--field', 'clock', '--namespace', NS)
    (c,) = docs(r.stdout)
    r = ev(live, 'echo', 'odom', '--once', '--field', 'header.stamp', '--namespace', NS)
    (o,) = docs(r.stdout)
    t_clock, t_odom = c['sec'] + 1e-9 * c['nanosec'], o['sec'] + 1e-9 * o['nanosec']
    print(f'\nclock {t_clock:.1f} s, then odom stamp {t_odom:.1f} s')
    assert t_clock > 0 and t_odom >= t_clock


def test_echo_once_gets_the_latched_loss_summary(live):
    r = ev(live, 'echo', 'loss/summary', '--once', '--namespace', NS)
    assert r.returncode == 0, r.stderr
    (arr,) = docs(r.stdout)
    (st,) = arr['status']
    assert st['name'] == 'loss_accountant' and st['level'] == '\0' and st['message'] == 'running summary'
    kv = {x['key']: x['value'] for x in st['values']}
    e = {k[len('energy_j.'):]: float(v) for k, v in kv.items() if k.startswith('energy_j.')}
    assert e['total_loss'] > 0
    assert e['total_loss'] == pytest.approx(e['pmsm_total'] + e['inverter_total'] + e['battery'], rel=1e-9)
    assert arr['header']['stamp']['nanosec'] == 0        # published on whole sim seconds (1 Hz)


def test_qos_matches_the_publishers(live):
    """Echo's QoS follows the publishers as ros2 topic echo's does (reliable / transient local when
    every publisher is); the latched summary is reliable transient local; the monitor's sampling QoS
    is best effort volatile keep-last 1, compatible with anything and never waited for."""
    from rclpy.qos import DurabilityPolicy as D, QoSProfile, ReliabilityPolicy as R

    from ev_bringup.introspect import Probe, matching_qos, sampling_qos
    with Probe('qos_probe', domain_id=int(live['ROS_DOMAIN_ID'])) as probe:
        probe.discover(30, need={f'{NS}/loss/summary', f'{NS}/odom'})
        summary = probe.publisher_qos(f'{NS}/loss/summary')
        odom = probe.publisher_qos(f'{NS}/odom')
    assert summary and odom
    q = matching_qos(summary)
    assert (q.durability, q.reliability, q.depth) == (D.TRANSIENT_LOCAL, R.RELIABLE, 10)
    q = matching_qos(odom)
    assert q.reliability == odom[0].reliability == R.RELIABLE
    assert q.durability == odom[0].durability           # volatile or transient local, as published
    q = matching_qos(odom, durability='volatile', reliability='best_effort', depth=3)
    assert (q.durability, q.reliability, q.depth) == (D.VOLATILE, R.BEST_EFFORT, 3)
    mixed = [QoSProfile(depth=1, reliability=R.RELIABLE, durability=D.TRANSIENT_LOCAL),
             QoSProfile(depth=1, reliability=R.BEST_EFFORT, durability=D.VOLATILE)]
    q = matching_qos(mixed)
    assert (q.durability, q.reliability) == (D.VOLATILE, R.BEST_EFFORT)
    q = sampling_qos()
    assert (q.durability, q.reliability, q.depth) == (D.VOLATILE, R.BEST_EFFORT, 1)


def test_field_paths_and_yaml_offline():
    """select_field / to_yaml on messages built here (no graph): indices, labels, bytes, errors."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from ev_bringup.introspect import IntrospectError, select_field, to_yaml
    from ev_msgs_py.convert import labelled
    m = labelled(1_500_000_000, ['a_w', 'b_nm'], [1.5, -2.0])
    assert select_field(m, 'position[1]') == -2.0
    assert select_field(m, 'b_nm') == -2.0
    assert select_field(m, 'header.stamp.nanosec') == 500_000_000
    assert to_yaml(select_field(m, 'header.stamp')) == 'sec: 1\nnanosec: 500000000\n'
    assert to_yaml(2.5) == '2.5\n'
    arr = DiagnosticArray(status=[DiagnosticStatus(level=DiagnosticStatus.WARN, name='/vcu', message='m',
                                                   values=[KeyValue(key='k', value='v')])])
    y = yaml.safe_load(to_yaml(arr))
    assert y['status'][0]['level'] == '\x01' and y['status'][0]['values'] == [{'key': 'k', 'value': 'v'}]
    for bad in ('position[9]', 'nope', 'header..x[', ''):
        with pytest.raises(IntrospectError):
            select_field(m, bad)


# ---------------------------------------------------------------------------------- ev monitor
MOTOR_ROW = re.compile(r'^(fl|fr|rl|rr)\s+(-?\d+\.\d+)\s+(\d+\.\d+) \|((?:\s+-?\d+\.\d)+) \|((?:\s+-?\d+\.\d)+) \|'
                       r'\s+(-?\d+\.\d)\s+(-?\d+\.\d %|-)')
SIM_TIME = re.compile(r'sim time\s+(\d+\.\d+) s')
SOC = re.compile(r'SOC (\d+\.\d+)')


def parse_screen(lines: list[str]) -> dict:
    out = {'motors': {}}
    for ln in lines:
        m = MOTOR_ROW.match(ln)
        if m:
            out['motors'][m.group(1)] = {'torque': float(m.group(2)), 'speed': float(m.group(3)),
                                         'pmsm': [float(x) for x in m.group(4).split()],
                                         'inverter': [float(x) for x in m.group(5).split()],
                                         'loss': float(m.group(6))}
        if ln.startswith('ev monitor') and (m := SIM_TIME.search(ln)):
            out['sim'] = float(m.group(1))
        if (m := SOC.search(ln)):
            out['soc'] = float(m.group(1))
        if ln.startswith('all '):
            out['all_torque'] = float(ln.split()[1])
        if ln.startswith('battery '):
            nums = re.findall(r'(-?\d+\.\d+) (V|A|kW)', ln)
            out['battery'] = {u: float(x) for x, u in nums}
        if 'total loss' in ln:
            out['total_loss_kj'] = float(re.search(r'total loss\s+(\d+\.\d+)', ln).group(1))
        if ln.startswith('diagnostics'):
            out['diagnostics'] = ln
    return out


def check_snapshot(s: dict):
    """Numbers of one dashboard snapshot: four motors, their sum, the battery, the energy."""
    assert set(s['motors']) == {'fl', 'fr', 'rl', 'rr'}, s
    for w, m in s['motors'].items():
        assert len(m['pmsm']) == 3 and len(m['inverter']) == 3
        assert all(x >= 0 for x in m['pmsm'] + m['inverter']), (w, m)
        assert m['loss'] == pytest.approx(sum(m['pmsm'] + m['inverter']), abs=0.35), (w, m)   # 0.05 rounding each
    assert s['all_torque'] == pytest.approx(sum(m['torque'] for m in s['motors'].values()), abs=0.03)
    assert 0.0 < s['soc'] <= 1.0
    b = s['battery']
    assert 40 < b['V'] < 60
    assert b['kW'] == pytest.approx(b['V'] * -b['A'] / 1e3, abs=0.002)      # power = U * -I (ROS sign)
    assert s['total_loss_kj'] > 0


def test_monitor_once_prints_a_plain_snapshot(live):
    r = ev(live, 'monitor', '--once', '--namespace', NS)
    assert r.returncode == 0, r.stderr
    assert '\x1b' not in r.stdout                      # plain text: no terminal control sequences
    s = parse_screen(r.stdout.splitlines())
    print('\n' + r.stdout)
    check_snapshot(s)
    assert s['sim'] > 0
    assert 'diagnostics' in s


def test_monitor_in_a_pseudo_terminal(live):
    import pexpect
    import pyte
    screen = pyte.Screen(120, 40)
    stream = pyte.ByteStream(screen)
    child = pexpect.spawn(EV, ['monitor', '--namespace', NS, '--rate', '5'], env=live, dimensions=(40, 120))
    raw = bytearray()
    try:
        tty_before = termios.tcgetattr(child.child_fd)

        def pump(until, timeout_s, what):
            end = time.monotonic() + timeout_s
            while time.monotonic() < end:
                try:
                    data = child.read_nonblocking(65536, timeout=0.2)
                    raw.extend(data)
                    stream.feed(data)
                except pexpect.TIMEOUT:
                    pass
                got = until()
                if got:
                    return got
            pytest.fail(f'timed out after {timeout_s} s waiting for {what}; screen:\n' + '\n'.join(screen.display))

        def full_screen():
            s = parse_screen(screen.display)
            return s if len(s['motors']) == 4 and 'soc' in s and 'total_loss_kj' in s and 'sim' in s else None
        first = pump(full_screen, 60, 'the four motors with numbers')
        check_snapshot(first)
        assert screen.cursor.hidden
        assert not termios.tcgetattr(child.child_fd)[3] & termios.ECHO      # keys do not scribble
        frames0, t0 = raw.count(b'\x1b[H'), time.monotonic()
        later = pump(lambda: (s := parse_screen(screen.display)).get('sim', 0) > first['sim'] + 1.0 and s,
                     60, 'sim time to advance')
        check_snapshot(later)
        from ev_msgs_py import contract as C
        if hasattr(C, 'DIAGNOSTICS'):      # the nodes publish diagnostics: one line per node with its level
            nodes = [f'{NS}/{n}' for n in ('cycle_player', 'vcu', *(f'motor_{w}' for w in C.WHEELS),
                                           'vehicle_sim', 'loss_accountant')]

            def diag_lines():
                rows = [ln.split() for ln in screen.display]
                named = {r[1]: r[0] for r in rows if len(r) >= 2 and r[1] in nodes}
                return named if len(named) == len(nodes) else None
            levels = pump(diag_lines, 30, 'a diagnostics line for every node')
            assert set(levels.values()) <= {'OK', 'WARN', 'ERROR', 'STALE'}, levels
        pump(lambda: time.monotonic() - t0 > 2.0, 10, 'two seconds of frames')
        rate = (raw.count(b'\x1b[H') - frames0) / (time.monotonic() - t0)
        text = '\n'.join(ln.rstrip() for ln in screen.display).rstrip()
        print(f'\nmonitor: sim time {first["sim"]} -> {later["sim"]} s, {rate:.1f} frames/s\n{text}')
        assert later['sim'] > first['sim']
        assert rate >= 2.0                                 # several times a second (asked for 5)
        assert raw.count(b'\x1b[2J') == 1                  # no full-screen clear per frame: redrawn in place
        assert b'\x1b[K' in raw
        child.sendintr()                                   # Ctrl-C
        try:
            while True:
                raw.extend(child.read_nonblocking(65536, timeout=10))
        except pexpect.EOF:
            pass
        tty_after = termios.tcgetattr(child.child_fd)
        child.close()
        assert child.exitstatus == 0 and child.signalstatus is None
        tail = bytes(raw[raw.rfind(b'\x1b[H'):])
        assert tail.endswith(b'\x1b[?25h\x1b[?1049l')       # cursor shown, main screen back
        assert tty_after[3] == tty_before[3]               # echo and line mode restored
    finally:
        if child.isalive():
            child.terminate(force=True)


def test_monitor_does_not_disturb_a_lockstep_run(domains, tmp_path):
    """A lockstep run with a monitor attached from before step 0 equals one without, to 1e-9."""
    d_mon, d_ref = domains.next_id(), domains.next_id()
    env_mon = domains.set(d_mon)
    log = open(tmp_path / 'monitor.txt', 'w')
    mon = subprocess.Popen([EV, 'monitor', '--rate', '10'], env=env_mon, stdout=log,
                           stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    env_ref = domains.set(d_ref)
    try:
        run = [EV, 'run', '--json', '--timeout', '300', '--max-steps', str(LOCKSTEP_STEPS)]
        with_mon = subprocess.Popen(run, env=env_mon, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        without = subprocess.Popen(run, env=env_ref, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        outs = []
        for p in (with_mon, without):
            out, err = p.communicate(timeout=400)
            assert p.returncode == 0, err[-3000:]
            outs.append(json.loads(out))
        a, b = outs
        assert mon.poll() is None
        mon.send_signal(signal.SIGINT)
        assert mon.wait(timeout=10) == 0
    finally:
        stop(mon)
        log.close()
    snaps = (tmp_path / 'monitor.txt').read_text().split('\n---\n')
    seen = [parse_screen(s.splitlines()) for s in snaps]
    sampled = [s for s in seen if len(s['motors']) == 4 and 'soc' in s]
    print(f'\nmonitor printed {len(seen)} snapshots, {len(sampled)} with the motors, sim time up to '
          f'{max(s.get("sim", 0) for s in sampled):.1f} s; steps {a["steps"]}, wall {a["player"].get("wall_time_s")} s '
          f'with the monitor, {b["player"].get("wall_time_s")} s without')
    assert sampled, 'the monitor never saw the graph'
    assert 0 < max(s['sim'] for s in sampled) <= LOCKSTEP_STEPS * 0.1 + 1e-6
    assert a['steps'] == b['steps'] == LOCKSTEP_STEPS and a['faults'] == b['faults'] == []
    for k in a['energy_j']:
        assert a['energy_j'][k] == pytest.approx(b['energy_j'][k], rel=1e-9, abs=1e-9), k
    for m in a['per_motor_energy_j']:
        for k, v in a['per_motor_energy_j'][m].items():
            assert v == pytest.approx(b['per_motor_energy_j'][m][k], rel=1e-9, abs=1e-9), (m, k)
    for k in ('duration_s', 'distance_m', 'mean_beta', 'tracking_rms_error_mps', 'tracking_max_error_mps',
              'traction_shortfall_energy_j', 'time_over_voltage_limit_s'):
        assert a[k] == pytest.approx(b[k], rel=1e-9, abs=1e-12), k


def test_dashboard_renders_known_messages_offline():
    """The dashboard's numbers from messages built here: per-motor loss sums, battery power from
    U * -I, energies in kJ, diagnostics per node (worst first seen as sent), sim time."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from rosgraph_msgs.msg import Clock

    from ev_bringup.verbs.monitor import Dashboard
    from ev_msgs_py import contract as C
    from ev_msgs_py.convert import battery_state, labelled, summary_array, time_msg
    dash = Dashboard(None, 'car')
    assert dash.topics['motor_fl'] == '/car/motors/fl/state' and dash.topics['diagnostics'] == '/car/diagnostics'
    ns = 12_300_000_000
    for i, w in enumerate(C.WHEELS):
        vals = dict.fromkeys(C.MOTOR_FIELDS, 0.0)
        vals.update(torque_nm=10.0 * (i + 1), speed_radps=30.0, pmsm_copper_w=1.0 + i, pmsm_iron_w=2.0,
                    pmsm_friction_w=0.5, inverter_conduction_w=0.25, inverter_dead_time_w=0.125,
                    inverter_switching_w=3.0, efficiency=0.9, available=1.0)
        dash.ingest(f'motor_{w}', [labelled(ns, C.MOTOR_FIELDS, [vals[k] for k in C.MOTOR_FIELDS])])
    dash.ingest('battery', [battery_state(ns, 50.0, 20.0, 0.8, 60.0)])
    vcu = dict.fromkeys(C.VCU_FIELDS, 0.0)
    vcu.update(beta=0.25, speed_mps=5.0, speed_reference_mps=5.01, tracking_error_mps=0.01, step_s=0.1,
               **{f'{w}_available': 1.0 for w in C.WHEELS})
    dash.ingest('vcu', [labelled(ns, C.VCU_FIELDS, [vcu[k] for k in C.VCU_FIELDS])])
    dash.ingest('clock', [Clock(clock=time_msg(ns))])
    dash.ingest('summary', [summary_array(12_000_000_000, 'loss_accountant',
                                          {'energy_j': {'total_loss': 12345.0, 'pmsm_copper': 1000.0}}, False)])
    text = dash.lines(5.0)
    s = parse_screen(text)
    print('\n' + '\n'.join(text))
    assert s['sim'] == 12.3
    assert [s['motors'][w]['torque'] for w in C.WHEELS] == [10.0, 20.0, 30.0, 40.0]
    assert [s['motors'][w]['loss'] for w in C.WHEELS] == [6.9, 7.9, 8.9, 9.9]
    assert s['all_torque'] == 100.0
    assert s['battery'] == {'V': 50.0, 'A': -20.0, 'kW': 1.0} and s['soc'] == 0.8
    assert s['total_loss_kj'] == 12.345
    assert '  faults    none' in text
    faults = [{'time_s': 3.1, 'component': 'rl', 'fault': 'timed out'}, {'time_s': 3.2, 'component': 'rl', 'fault': 'timed out'},
              {'time_s': 3.3, 'component': 'rl', 'fault': 'failed'}]
    dash.ingest('summary', [summary_array(12_000_000_000, 'loss_accountant',
                                          {'energy_j': {'total_loss': 12345.0}, 'faults': faults}, False)])
    assert '  faults    rl timed out x2 (3.10-3.20 s); rl failed at 3.30 s' in dash.lines(5.0)
    dash.ingest('summary', [summary_array(12_000_000_000, 'loss_accountant',
                                          {'energy_j': {'total_loss': 12345.0}, 'faults': []}, False)])
    assert any('beta  0.250' in ln for ln in text) and any('error +0.0100 m/s' in ln for ln in text)
    assert 'diagnostics  no diagnostics yet' in text
    # a row stays parseable whatever its numbers: a large loss next to 100 %, and a negative
    # efficiency as a bag recorded before the 0-when-nothing-is-recovered rule may carry
    for eff, loss_w, want in ((1.0, 12345.6, '100.0 %'), (-1.058, 58.6, '-105.8 %')):
        vals.update(torque_nm=-1.0, pmsm_copper_w=loss_w, pmsm_iron_w=0.0, pmsm_friction_w=0.0,
                    inverter_conduction_w=0.0, inverter_dead_time_w=0.0, inverter_switching_w=0.0,
                    efficiency=eff)
        dash.ingest('motor_rr', [labelled(ns, C.MOTOR_FIELDS, [vals[k] for k in C.MOTOR_FIELDS])])
        rows = [MOTOR_ROW.match(ln) for ln in dash.lines(5.0)]
        rr = [m for m in rows if m and m.group(1) == 'rr']
        assert len(rr) == 1 and float(rr[0].group(6)) == loss_w and rr[0].group(7) == want, dash.lines(5.0)
        assert len([m for m in rows if m]) == 4
    # staleness: rr's newest state 1.3 s of sim time behind the clock, the rest current; then no
    # step message for 10 s of wall time
    assert not any(x in ln for ln in dash.lines(5.0) for x in ('STALE', 'NO NEW DATA', 'UNAVAILABLE'))
    dash.ingest('motor_rr', [labelled(ns - 1_300_000_000, C.MOTOR_FIELDS, [vals[k] for k in C.MOTOR_FIELDS])])
    text = dash.lines(5.0)
    assert [ln.split()[0] for ln in text if 'STALE' in ln] == ['rr'], text
    assert 'STALE (last at 11.00 s)' in next(ln for ln in text if ln.startswith('rr '))
    assert 'NO NEW DATA' not in text[0]
    vcu.update(rr_available=0.0)          # the VCU has marked rr failed
    dash.ingest('vcu', [labelled(ns, C.VCU_FIELDS, [vcu[k] for k in C.VCU_FIELDS])])
    assert next(ln for ln in dash.lines(5.0) if ln.startswith('rr ')).endswith(
        'UNAVAILABLE (VCU)  STALE (last at 11.00 s)')
    dash.last_step_wall -= 10.0
    assert 'NO NEW DATA FOR 10 s' in dash.lines(5.0)[0]
    st = [DiagnosticStatus(level=DiagnosticStatus.OK, name='/car/motor_fl', message='ok'),
          DiagnosticStatus(level=DiagnosticStatus.WARN, name='/car/vcu', message='torque limit binding')]
    dash.ingest('diagnostics', [DiagnosticArray(status=[x]) for x in st])
    dash.ingest('diagnostics', [DiagnosticArray(status=[DiagnosticStatus(
        level=DiagnosticStatus.ERROR, name='/car/motor_fl', message='stale')])])
    text = dash.lines(5.0)
    i = text.index('diagnostics')
    assert [ln.split() for ln in text[i + 1:]] == [['ERROR', '/car/motor_fl', 'stale'],
                                                   ['WARN', '/car/vcu', 'torque', 'limit', 'binding']]


def test_monitor_quits_on_q(live):
    """q quits like Ctrl-C: exit code 0, cursor shown, main screen back."""
    import pexpect
    child = pexpect.spawn(EV, ['monitor', '--namespace', NS, '--rate', '10'], env=live, dimensions=(40, 120))
    try:
        child.expect(re.compile(rb'\nrr +-?\d+\.\d+ +\d+\.\d+ \|'), timeout=60)
        child.send('q')
        child.expect(pexpect.EOF, timeout=10)
        out = child.before
        child.close()
        assert child.exitstatus == 0
        assert out.endswith(b'\x1b[?25h\x1b[?1049l')
    finally:
        if child.isalive():
            child.terminate(force=True)
