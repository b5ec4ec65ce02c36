"""Every message handler against bad messages (issue 6): NaN/inf/huge torque commands, wrong array
lengths or joint names, stamps from the past or the far future, duplicates, out-of-order input.
The receiver rejects or clamps, reports it on diagnostics, and carries on: the answers to the
valid steps are exactly those of a clean run.

The nodes are built in this process (own rclpy Context, no executor, no DDS traffic needed): the
subscription callbacks are called directly and the publishers are replaced by recorders.
Property-based (hypothesis): random garbage interleaved with a valid step sequence.
"""
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

NS = 1_000_000_000
DT_NS = 100_000_000


@pytest.fixture(scope='module')
def ctx(domains):
    import rclpy
    domains.set(domains.next_id())
    c = rclpy.Context()
    rclpy.init(context=c)
    yield c
    rclpy.shutdown(context=c)


class Recorder:
    def __init__(self):
        self.msgs = []

    def get_subscription_count(self):
        return 0

    def publish(self, msg):      # a copy: nodes refill their outgoing messages
        from rclpy.serialization import deserialize_message, serialize_message
        self.msgs.append(deserialize_message(serialize_message(msg), type(msg)))


def make(ctx, cls, name, **params):
    from rclpy.parameter import Parameter
    node = cls(node_name=name, context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
    recs = {}
    for attr in list(vars(node)):
        if attr.startswith('pub_'):
            recs[attr] = Recorder()
            setattr(node, attr, recs[attr])
    def key(topic):
        t = topic.lstrip('/')
        return t if t.startswith('motors/') else t.rsplit('/', 1)[-1]
    subs = {key(s.topic_name): s.callback for s in node.subscriptions}
    return node, subs, recs


# ------------------------------------------------------------------------------ messages
def js(ns, names, position=(), velocity=(), effort=()):
    from sensor_msgs.msg import JointState
    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = ns // NS, ns % NS
    m.name = list(names)
    m.position, m.velocity, m.effort = [float(x) for x in position], [float(x) for x in velocity], [float(x) for x in effort]
    return m


def reference(k, v=5.0):
    from ev_msgs_py import contract as C
    return js(k * DT_NS, C.REFERENCE_FIELDS, position=(v, v + 0.1, 0.1, 0.0, 0.5 * k, float(k), 0.0))


def command(k, t=20.0):
    from ev_msgs_py import contract as C
    return js(k * DT_NS, C.COMMAND_NAMES, effort=(t, t, 0.9 * t, 0.9 * t, 0.0, 0.0, 0.0, 0.0))


def wheels(k, w=20.0 + 0.0):
    from ev_msgs_py import contract as C
    return js(k * DT_NS, C.WHEEL_JOINTS, position=(0.0,) * 4, velocity=(w + 0.1 * k,) * 4, effort=(0.0,) * 4)


bad_value = st.sampled_from([math.nan, math.inf, -math.inf])


@st.composite
def garbage_for_motor(draw, k):
    """A message the motor node must not act on while it is at step k."""
    from ev_msgs_py import contract as C
    kind = draw(st.sampled_from(['cmd_nan', 'cmd_len', 'cmd_names', 'cmd_past', 'cmd_future', 'cmd_dup',
                                 'js_nan', 'js_len', 'js_names', 'js_past', 'ref_bad_dt', 'ref_len']))
    if kind == 'cmd_nan':
        e = [20.0] * 8
        e[draw(st.integers(0, 7))] = draw(bad_value)
        return 'command', js(k * DT_NS, C.COMMAND_NAMES, effort=e)
    if kind == 'cmd_len':
        n = draw(st.integers(0, 12).filter(lambda n: n != 8))
        return 'command', js(k * DT_NS, C.COMMAND_NAMES[:n] if n <= 8 else C.COMMAND_NAMES + ('x',) * (n - 8),
                             effort=[1.0] * n)
    if kind == 'cmd_names':
        names = list(C.COMMAND_NAMES)
        names[draw(st.integers(0, 7))] = draw(st.text(max_size=8))
        if names == list(C.COMMAND_NAMES):
            names[0] = 'bogus'
        return 'command', js(k * DT_NS, names, effort=[1e3] * 8)
    if kind == 'cmd_past':
        return 'command', command(k - draw(st.integers(2, 50)), t=draw(st.floats(-500, 500)))
    if kind == 'cmd_future':
        return 'command', command(k + draw(st.integers(1005, 10**6)), t=draw(st.floats(-500, 500)))
    if kind == 'cmd_dup':
        return 'command_late', command(k, t=draw(st.floats(-500, 500)))
    if kind == 'js_nan':
        v = [20.0] * 4
        v[draw(st.integers(0, 3))] = draw(bad_value)
        return 'joint_states', js((k + 1) * DT_NS, C.WHEEL_JOINTS, position=[0.0] * 4, velocity=v, effort=[0.0] * 4)
    if kind == 'js_len':
        return 'joint_states', js((k + 1) * DT_NS, C.WHEEL_JOINTS[:draw(st.integers(0, 3))], velocity=[1.0, 2.0])
    if kind == 'js_names':
        return 'joint_states', js((k + 1) * DT_NS, ('a', 'b', 'c', 'd'), velocity=[1.0] * 4)
    if kind == 'js_past':
        return 'joint_states', wheels(k - draw(st.integers(2, 50)))
    if kind == 'ref_bad_dt':
        m = reference(k + 1)
        m.position[2] = draw(st.sampled_from([0.0, -0.1, math.nan, math.inf]))
        return 'reference', m
    return 'reference', js((k + 1) * DT_NS, C.REFERENCE_FIELDS[:3], position=[1.0, 2.0, 0.1])


def motor_run(ctx, name, steps, garbage=None):
    """Drive a motor node through ``steps`` valid steps; garbage[k] is injected during step k.
    Returns the published (joint efforts, state values) and the node's diagnostics counts."""
    from ev_motor_sim.motor_sim_node import MotorSimNode
    node, subs, recs = make(ctx, MotorSimNode, name, wheel='rl')
    try:
        late = []
        for k in range(steps):
            subs['reference'](reference(k))
            subs['joint_states'](wheels(k))
            for topic, msg in (garbage or {}).get(k, []):
                if topic == 'command_late':
                    late.append(msg)
                else:
                    subs[topic](msg)
            subs['command'](command(k, t=10.0 + k))
            for msg in late:
                subs['command'](msg)
            late.clear()
        subs['joint_states'](wheels(steps))
        return by_stamp(recs['pub_joint'].msgs, 'effort'), by_stamp(recs['pub_state'].msgs, 'position'), dict(node.diag.counts)
    finally:
        node.destroy_node()


def by_stamp(msgs, field):
    """(stamp, values) per step; a repeated answer (a duplicate input is answered like a re-sent
    step) must equal the first one."""
    out = {}
    for m in msgs:
        key = (m.header.stamp.sec, m.header.stamp.nanosec)
        v = getattr(m, field)
        vals = repr(tuple(v)) if hasattr(v, '__len__') else repr(v)
        assert out.setdefault(key, vals) == vals, key
    return sorted(out.items())


_clean = {}
_names = iter(range(10**6))


def garbage_examples(n):
    """A hypothesis test over ``n`` random garbage sequences (the node fixture is reused)."""
    def wrap(f):
        return settings(max_examples=n, deadline=None, suppress_health_check=[
            HealthCheck.function_scoped_fixture, HealthCheck.too_slow])(given(data=st.data())(f))
    return wrap


def clean_and_garbage_runs(ctx, data, key, run, garbage_at, steps, first):
    """(clean run, run with garbage, the garbage): ``garbage_at(k)`` draws up to three bad
    messages injected during step k, for steps ``first``..``steps``-1. The clean run is made once."""
    if key not in _clean:
        _clean[key] = run(ctx, f'{key}_clean', steps)
    garbage = {k: data.draw(st.lists(garbage_at(k), max_size=3), label=f'garbage at step {k}')
               for k in range(first, steps)}
    return _clean[key], run(ctx, f'{key}_g{next(_names)}', steps, garbage), garbage


@garbage_examples(60)
def test_motor_sim_ignores_any_garbage_and_answers_the_valid_steps_unchanged(ctx, data):
    steps = 6
    (clean_joints, clean_states, _), (joints, states, counts), garbage = clean_and_garbage_runs(
        ctx, data, 'motor', motor_run, garbage_for_motor, steps, 1)
    assert joints == clean_joints
    assert states == clean_states
    n_bad = sum(1 for g in garbage.values() for topic, _ in g if topic != 'command_late')
    rejected = rejections(counts)
    assert rejected == n_bad, counts


def test_motor_sim_clamps_a_huge_torque_command_and_says_so(ctx):
    from ev_motor_sim.motor_sim_node import MotorSimNode
    node, subs, recs = make(ctx, MotorSimNode, 'motor_huge', wheel='fl')
    try:
        subs['reference'](reference(0))
        subs['joint_states'](wheels(0))
        subs['command'](command(0, t=1e300))
        (effort,) = recs['pub_joint'].msgs[0].effort
        limit = node.core.drive.torque_limit_nm(wheels(0).velocity[0])
        assert node.core.command == pytest.approx(limit, rel=1e-12)
        assert 0.0 < effort <= limit
        assert node.diag.flags['torque limit'][0] == b'\x01'        # WARN
    finally:
        node.destroy_node()


def timeout_event(k, wheel):
    from std_msgs.msg import Header
    h = Header(frame_id=wheel)
    h.stamp.sec, h.stamp.nanosec = (k * DT_NS) // NS, (k * DT_NS) % NS
    return h


def vcu_status_fields(msg):
    from ev_msgs_py import contract as C
    return dict(zip(C.VCU_FIELDS, msg.position))


@st.composite
def garbage_for_vcu(draw, k):
    from ev_msgs_py import contract as C
    kind = draw(st.sampled_from(['ref_nan', 'ref_len', 'ref_past', 'ref_future', 'ref_names',
                                 'js_nan', 'js_len', 'js_future', 'timeout_bad']))
    if kind == 'ref_nan':
        m = reference(k)
        m.position[draw(st.sampled_from([0, 1, 3, 4]))] = draw(bad_value)
        return 'reference', m
    if kind == 'ref_len':
        return 'reference', js(k * DT_NS, C.REFERENCE_FIELDS, position=[1.0] * draw(st.integers(0, 6)))
    if kind == 'ref_past':
        return 'reference', reference(k - draw(st.integers(2, 40)), v=draw(st.floats(0, 40)))
    if kind == 'ref_future':
        return 'reference', reference(k + draw(st.integers(1005, 10**5)), v=draw(st.floats(0, 40)))
    if kind == 'ref_names':
        return 'reference', js(k * DT_NS, ['speed'] * 7, position=[1.0] * 7)
    if kind == 'js_nan':
        m = wheels(k)
        m.velocity[draw(st.integers(0, 3))] = draw(bad_value)
        return 'joint_states', m
    if kind == 'js_len':
        return 'joint_states', js(k * DT_NS, C.WHEEL_JOINTS, velocity=[1.0] * draw(st.integers(0, 3)))
    if kind == 'js_future':
        return 'joint_states', wheels(k + draw(st.integers(1005, 10**5)))
    return 'motors/timeouts', timeout_event(k, draw(st.text(max_size=4).filter(lambda t: t not in ('fl', 'fr', 'rl', 'rr'))))


def vcu_run(ctx, name, steps, garbage=None):
    from ev_vcu.vcu_node import VcuNode
    node, subs, recs = make(ctx, VcuNode, name)
    try:
        for k in range(steps):
            for topic, msg in (garbage or {}).get(k, []):
                subs[topic](msg)
            subs['reference'](reference(k))
            subs['joint_states'](wheels(k))
        return ([tuple(m.effort) for m in recs['pub_cmd'].msgs], [tuple(m.position) for m in recs['pub_status'].msgs],
                dict(node.diag.counts))
    finally:
        node.destroy_node()


@garbage_examples(50)
def test_vcu_ignores_any_garbage_and_commands_the_valid_steps_unchanged(ctx, data):
    steps = 6
    clean, (cmds, status, counts), garbage = clean_and_garbage_runs(ctx, data, 'vcu', vcu_run, garbage_for_vcu, steps, 2)
    assert cmds == clean[0]
    assert repr(status) == repr(clean[1])          # repr: beta may be NaN
    n_bad = sum(len(g) for g in garbage.values())
    assert rejections(counts) == n_bad, counts


def test_vcu_marks_a_silent_motor_failed_after_the_set_number_of_steps(ctx):
    from ev_vcu.vcu_node import VcuNode
    node, subs, recs = make(ctx, VcuNode, 'vcu_fail', motor_stale_steps=3)
    try:
        subs['motors/timeouts'](timeout_event(1, 'rl'))        # one silent step: not yet failed
        for k in range(12):
            subs['reference'](reference(k, v=8.0))
            subs['joint_states'](wheels(k, w=32.0))
            if k >= 4:                           # the plant went on without rl for steps 4, 5, 6, ...
                subs['motors/timeouts'](timeout_event(k, 'rl'))
                subs['motors/timeouts'](timeout_event(k, 'rl'))     # a repeat changes nothing
        avail = [vcu_status_fields(m)['rl_available'] for m in recs['pub_status'].msgs]
        # the plant reports step k's timeout before it publishes the state that starts step k+1:
        # three silent steps in a row (4, 5, 6) are known when step 7 is commanded
        assert avail[:7] == [1.0] * 7 and avail[7:] == [0.0] * 5, avail
        rl = [m.effort[2] for m in recs['pub_cmd'].msgs]
        assert all(t == 0.0 for t in rl[7:]) and rl[6] != 0.0
        for c, st in zip(recs['pub_cmd'].msgs[7:], recs['pub_status'].msgs[7:]):   # the others take it all
            f = vcu_status_fields(st)
            assert sum(c.effort[:4]) == pytest.approx(f['motor_demand_nm'] - f['unmet_nm'], rel=1e-12)
            assert all(abs(t) > 0.1 for t in (c.effort[0], c.effort[1], c.effort[3]))
        assert node.diag.counts['motor rl failed'] == 1
    finally:
        node.destroy_node()


# ------------------------------------------------------------------------------ plant and accountant
def status(k, brake=-2.0, avail=(1.0, 1.0, 1.0, 1.0), beta=0.4):
    from ev_msgs_py import contract as C
    f = dict(step_s=0.1, speed_reference_mps=5.0, speed_mps=5.0, tracking_error_mps=0.0, wheel_torque_nm=40.0,
             motor_demand_nm=40.0, friction_brake_nm=brake, unmet_nm=0.0, beta=beta, integrator_nm=0.0,
             feedforward_nm=40.0, loop_index=0.0, **{f'{w}_available': a for w, a in zip(('fl', 'fr', 'rl', 'rr'), avail)})
    return js(k * DT_NS, C.VCU_FIELDS, position=[f[n] for n in C.VCU_FIELDS])


def motor_joint(k, w, t):
    return js(k * DT_NS, [f'{w}_wheel_joint'], position=[0.0], velocity=[20.0], effort=[t])


def motor_state(k, w, t):
    from ev_msgs_py import contract as C
    vals = dict.fromkeys(C.MOTOR_FIELDS, 0.0)
    vals.update(torque_command_nm=t, torque_nm=t, speed_radps=20.0 + 0.01 * k, torque_limit_nm=80.0, pmsm_copper_w=0.1 * t * t,
                pmsm_iron_w=50.0, pmsm_friction_w=4.0, inverter_conduction_w=1.0, inverter_dead_time_w=2.0,
                inverter_switching_w=20.0, available=1.0)
    vals['output_w'] = t * vals['speed_radps']
    vals['dc_power_w'] = vals['output_w'] + 0.1 * t * t + 77.0
    return js(k * DT_NS, C.MOTOR_FIELDS, position=[vals[n] for n in C.MOTOR_FIELDS])


@st.composite
def garbage_for_plant(draw, k):
    from ev_msgs_py import contract as C
    w = draw(st.sampled_from(['fl', 'fr', 'rl', 'rr']))
    kind = draw(st.sampled_from(['mj_nan', 'mj_name', 'mj_len', 'ms_nan', 'ms_labels', 'st_nan', 'st_len',
                                 'ref_dt', 'ref_future', 'st_past']))
    if kind == 'mj_nan':
        return f'motors/{w}/joint_state', motor_joint(k, w, draw(bad_value))
    if kind == 'mj_name':
        return f'motors/{w}/joint_state', js(k * DT_NS, ['x_wheel_joint'], [0.0], [0.0], [1.0])
    if kind == 'mj_len':
        return f'motors/{w}/joint_state', js(k * DT_NS, [f'{w}_wheel_joint'], [0.0], [0.0], [1.0, 2.0])
    if kind == 'ms_nan':
        m = motor_state(k, w, 5.0)
        m.position[draw(st.integers(0, len(C.MOTOR_FIELDS) - 1))] = draw(bad_value)
        return f'motors/{w}/state', m
    if kind == 'ms_labels':
        m = motor_state(k, w, 5.0)
        m.name[draw(st.integers(0, len(C.MOTOR_FIELDS) - 1))] = 'bogus_w'
        return f'motors/{w}/state', m
    if kind == 'st_nan':
        m = status(k)
        m.position[draw(st.sampled_from([0, 6] + list(range(11, 16))))] = draw(bad_value)
        return 'status', m
    if kind == 'st_len':
        return 'status', js(k * DT_NS, C.VCU_FIELDS[:5], position=[1.0] * 5)
    if kind == 'ref_dt':
        m = reference(k)
        m.position[2] = draw(st.sampled_from([0.0, -1.0, math.nan]))
        return 'reference', m
    if kind == 'ref_future':
        return 'reference', reference(k + draw(st.integers(1005, 10**5)))
    return 'status', status(k - draw(st.integers(2, 30)), brake=-99.0)


def plant_run(ctx, name, steps, garbage=None):
    from ev_motor_sim.vehicle_sim_node import VehicleSimNode
    node, subs, recs = make(ctx, VehicleSimNode, name)
    try:
        subs['reference'](reference(0, v=5.0))
        for k in range(steps):
            for topic, msg in (garbage or {}).get(k, []):
                subs[topic](msg)
            if k:
                subs['reference'](reference(k, v=5.0))
            subs['status'](status(k))
            for i, w in enumerate(('fl', 'fr', 'rl', 'rr')):
                subs[f'motors/{w}/joint_state'](motor_joint(k, w, 10.0 + i))
            send_motor_states(subs, k)
        return (by_stamp(recs['pub_joints'].msgs, 'velocity'), by_stamp(recs['pub_battery'].msgs, 'voltage'),
                dict(node.diag.counts))
    finally:
        node.destroy_node()


@garbage_examples(40)
def test_plant_ignores_any_garbage_and_integrates_the_valid_steps_unchanged(ctx, data):
    steps = 5
    clean, (joints, battery, counts), garbage = clean_and_garbage_runs(
        ctx, data, 'plant', plant_run, garbage_for_plant, steps, 2)
    assert joints == clean[0] and battery == clean[1]
    assert len(battery) == steps
    assert rejections(counts) == in_window(garbage), counts


def accountant_run(ctx, name, steps, garbage=None):
    from ev_motor_sim.loss_accountant_node import LossAccountantNode
    node, subs, recs = make(ctx, LossAccountantNode, name)
    try:
        for k in range(steps):
            for topic, msg in (garbage or {}).get(k, []):
                subs[topic](msg)
            subs['status'](status(k, beta=math.nan if k == 1 else 0.4))     # NaN beta is legal
            send_motor_states(subs, k)
        return repr(node.core.energy_j), node.core.steps, dict(node.diag.counts)
    finally:
        node.destroy_node()


@garbage_examples(40)
def test_accountant_ignores_any_garbage_and_counts_the_valid_steps_unchanged(ctx, data):
    steps = 5
    def for_accountant(k):            # what it subscribes to: vcu/status and the motor states
        return garbage_for_plant(k).filter(lambda g: g[0] != 'reference' and 'joint_state' not in g[0])
    clean, (energy, n, counts), garbage = clean_and_garbage_runs(
        ctx, data, 'acc', accountant_run, for_accountant, steps, 2)
    assert (energy, n) == clean[:2] and n == steps
    assert rejections(counts) == in_window(garbage), counts


def send_motor_states(subs, k):
    """Step k's four motor states (loss reports) into a node's subscriptions."""
    for i, w in enumerate(('fl', 'fr', 'rl', 'rr')):
        subs[f'motors/{w}/state'](motor_state(k, w, 10.0 + i))


def rejections(counts) -> int:
    """Messages a node reported as rejected (its diagnostics counters), over all topics."""
    return sum(v for k, v in counts.items() if k.startswith('rejected'))


def in_window(garbage) -> int:
    """Garbage a node must reject: all but well-formed messages for steps it already closed
    (those are repeats of a re-sent step and are answered or ignored as such)."""
    return sum(1 for k, g in garbage.items() for _, m in g
               if m.header.stamp.sec * NS + m.header.stamp.nanosec >= k * DT_NS)


@st.composite
def garbage_for_player(draw, k):
    """joint_states the player must not take as the end of step k (it is waiting for t_k+1)."""
    from ev_msgs_py import contract as C
    kind = draw(st.sampled_from(['nan', 'names', 'len', 'off_grid', 'ahead']))
    if kind == 'nan':
        m = wheels(k + 1)
        m.velocity[draw(st.integers(0, 3))] = draw(bad_value)
        return m
    if kind == 'names':
        return js((k + 1) * DT_NS, ('a', 'b', 'c', 'd'), velocity=[1.0] * 4)
    if kind == 'len':
        return js((k + 1) * DT_NS, C.WHEEL_JOINTS[:2], velocity=[1.0] * 2)
    if kind == 'off_grid':
        return js((k + 1) * DT_NS + draw(st.integers(1, DT_NS - 1)), C.WHEEL_JOINTS, velocity=[1.0] * 4)
    return wheels(k + 1 + draw(st.integers(1, 10**4)))


def player_run(ctx, name, steps, garbage=None):
    from ev_cycle_player.cycle_player_node import CyclePlayer
    node, subs, recs = make(ctx, CyclePlayer, name, start_timeout_s=0.0, max_steps=steps)
    try:
        node.check_ready()                         # start now (no executor here)
        for k in range(steps):
            for msg in (garbage or {}).get(k, []):
                subs['joint_states'](msg)
            subs['joint_states'](wheels(k + 1))
        return (by_stamp(recs['pub_ref'].msgs, 'position'), node.done_future.done(), dict(node.diag.counts))
    finally:
        node.destroy_node()


@garbage_examples(40)
def test_player_steps_only_on_the_valid_end_of_each_step(ctx, data):
    steps = 6
    clean, (refs, done, counts), garbage = clean_and_garbage_runs(
        ctx, data, 'player', player_run, garbage_for_player, steps, 0)
    assert refs == clean[0] and len(refs) == steps and done is True
    assert rejections(counts) == sum(len(g) for g in garbage.values())


# ------------------------------------------------------------------------------ failed motors coming back
class FakeClock:
    """time.monotonic for a node module: the test moves it (no sleeping)."""

    def __init__(self):
        self.now = 1000.0

    def monotonic(self):
        return self.now


def test_vcu_takes_a_failed_motor_back_after_the_set_number_of_answered_steps(ctx):
    from ev_vcu.vcu_node import VcuNode
    for recover, want in ((3, [1.0] * 4 + [0.0] * 6 + [1.0] * 4), (0, [1.0] * 4 + [0.0] * 10)):
        node, subs, recs = make(ctx, VcuNode, f'vcu_back_{recover}', motor_stale_steps=3, motor_recover_steps=recover)
        try:
            for k in range(14):
                subs['reference'](reference(k, v=8.0))
                subs['joint_states'](wheels(k, w=32.0))
                if k in (1, 2, 3):                       # silent 1-3: failed from step 4
                    subs['motors/timeouts'](timeout_event(k, 'rl'))
                if k == 5 or k >= 7:                     # answers 5, then 7, 8, 9 in a row: back from 10
                    subs['motors/answering'](timeout_event(k, 'rl'))
                    subs['motors/answering'](timeout_event(k, 'rl'))     # a repeat changes nothing
            avail = [vcu_status_fields(m)['rl_available'] for m in recs['pub_status'].msgs]
            assert avail == want, (recover, avail)
            rl = [m.effort[2] for m in recs['pub_cmd'].msgs]
            assert all(t == 0.0 for t, a in zip(rl, avail) if not a) and all(rl[k] != 0.0 for k in range(14) if avail[k])
            assert node.diag.counts.get('motor rl re-admitted', 0) == (1 if recover else 0)
        finally:
            node.destroy_node()


def test_plant_says_when_a_failed_motor_answers_and_waits_longer_for_a_motor_never_heard(ctx, monkeypatch):
    """motors/answering: once per step a drive marked failed answers (the step in flight or the
    one just done). Timeouts: motor_timeout_s for a motor heard before, first_answer_timeout_s
    while it has never been heard on that topic (start-up discovery can take seconds)."""
    import ev_motor_sim.vehicle_sim_node as vsn
    from ev_msgs_py import convert as X
    clock = FakeClock()
    monkeypatch.setattr(vsn, 'time', clock)
    node, subs, recs = make(ctx, vsn.VehicleSimNode, 'plant_timeouts', motor_timeout_s=0.3, first_answer_timeout_s=10.0)
    wheels_ = ('fl', 'fr', 'rl', 'rr')
    try:
        subs['reference'](reference(0))
        subs['status'](status(0))
        for w in ('fl', 'fr', 'rl'):                     # rr has never answered
            subs[f'motors/{w}/joint_state'](motor_joint(0, w, 10.0))
        clock.now += 5.0
        node.check_timeouts()
        assert recs['pub_joints'].msgs[-1].header.stamp.nanosec == 0      # still waiting (only the initial state)
        subs['motors/rr/joint_state'](motor_joint(0, 'rr', 10.0))      # rr matched late: step 0 goes on
        assert X.stamp_ns(recs['pub_joints'].msgs[-1].header.stamp) == DT_NS
        send_motor_states(subs, 0)
        # step 1: rr silent, heard before: 0.3 s
        subs['reference'](reference(1))
        subs['status'](status(1))
        for w in ('fl', 'fr', 'rl'):
            subs[f'motors/{w}/joint_state'](motor_joint(1, w, 10.0))
        clock.now += 0.31
        node.check_timeouts()
        assert [X.read_motor_timeout(h) for h in recs['pub_timeouts'].msgs] == [(3, DT_NS)]
        assert X.stamp_ns(recs['pub_joints'].msgs[-1].header.stamp) == 2 * DT_NS
        # step 2: the VCU has marked rl failed; rl answers anyway (before and after the step is done)
        for w in ('fl', 'fr', 'rl'):
            subs[f'motors/{w}/state'](motor_state(1, w, 10.0))
        subs['reference'](reference(2))
        subs['status'](status(2, avail=(1.0, 1.0, 0.0, 1.0)))
        subs['motors/rl/joint_state'](motor_joint(2, 'rl', 10.0))
        subs['motors/rl/joint_state'](motor_joint(2, 'rl', 10.0))   # a repeat: said once
        for w in ('fl', 'fr', 'rr'):
            subs[f'motors/{w}/joint_state'](motor_joint(2, w, 10.0))
        assert X.stamp_ns(recs['pub_joints'].msgs[-1].header.stamp) == 3 * DT_NS   # not waited for
        subs['reference'](reference(3))
        subs['status'](status(3, avail=(1.0, 1.0, 0.0, 1.0)))
        for w in ('fl', 'fr', 'rr'):
            subs[f'motors/{w}/joint_state'](motor_joint(3, w, 10.0))
        subs['motors/rl/joint_state'](motor_joint(3, 'rl', 10.0))  # after its step was integrated
        assert [X.read_motor_timeout(h) for h in recs['pub_answering'].msgs] == [(2, 2 * DT_NS), (2, 3 * DT_NS)]
        assert [wheels_[i] for i, _ in map(X.read_motor_timeout, recs['pub_timeouts'].msgs)] == ['rr']
    finally:
        node.destroy_node()
