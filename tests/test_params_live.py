"""Parameters on live nodes, through the standard parameter services (rcl_interfaces SetParameters,
via rclpy's AsyncParameterClient): a bad value is refused with the reason and the old value kept;
the VCU's PI gains are tunable at runtime and reach the controller; read-only parameters stay put;
nodes refuse to start on a bad configuration. Every node runs in-process with its own rclpy Context
in a fresh ROS domain (loopback only)."""
import subprocess
import sys
from pathlib import Path

import pytest

import rclpy
from rclpy.context import Context
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient

from ev_core.params import ParameterError
from ev_cycle_player.cycle_player_node import CyclePlayer
from ev_motor_sim.loss_accountant_node import LossAccountantNode
from ev_motor_sim.motor_sim_node import MotorSimNode
from ev_motor_sim.vehicle_sim_node import VehicleSimNode
from ev_vcu.vcu_node import VcuNode

GAINS = ('kp_nm_per_mps', 'ki_nm_per_m', 'integrator_limit_nm')


@pytest.fixture(scope='module')
def ros(domains):
    domain = domains.next_id()
    domains.set(domain)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    ex = SingleThreadedExecutor(context=ctx)
    tester = rclpy.create_node('param_tester', context=ctx)
    ex.add_node(tester)
    yield ctx, ex, tester
    ex.shutdown()
    tester.destroy_node()
    rclpy.shutdown(context=ctx)


@pytest.fixture
def vcu(ros):
    """A fresh VCU (default gains) and a parameter client connected to its services."""
    ctx, ex, tester = ros
    node = VcuNode(context=ctx)
    ex.add_node(node)
    client = AsyncParameterClient(tester, node.get_fully_qualified_name())
    assert client.wait_for_services(timeout_sec=10.0)
    yield node, client, ex
    ex.remove_node(node)
    node.destroy_node()


def done(ex, future):
    ex.spin_until_future_complete(future, timeout_sec=10.0)
    assert future.done(), 'no answer from the parameter service in 10 s'
    return future.result()


def remote_value(client, ex, name):
    return parameter_value_to_python(done(ex, client.get_parameters([name])).values[0])


def set_remote(client, ex, name, value):
    return done(ex, client.set_parameters([Parameter(name, value=value)])).results[0]


def gains(node):
    g = node.core.gains
    return (g.kp_nm_per_mps, g.ki_nm_per_m, g.integrator_limit_nm)


def test_gains_are_tunable_at_runtime_and_reach_the_controller(vcu):
    node, client, ex = vcu
    assert gains(node) == (150.0, 30.0, 200.0)
    r = set_remote(client, ex, 'kp_nm_per_mps', 250.0)
    assert r.successful, r.reason
    assert remote_value(client, ex, 'kp_nm_per_mps') == 250.0
    assert gains(node) == (250.0, 30.0, 200.0)
    # an integer is taken as the double it names (ros2 param set /vcu kp_nm_per_mps 100)
    r = set_remote(client, ex, 'kp_nm_per_mps', 100)
    assert r.successful, r.reason
    assert node.get_parameter('kp_nm_per_mps').type_ == Parameter.Type.DOUBLE
    assert gains(node) == (100.0, 30.0, 200.0)
    # the controller uses the new gain: 1 m/s of error (same speed and next target, so the same
    # feedforward) is 100 N m more wheel torque than none
    def wheel(ref_now):
        node.core.integrator = 0.0
        return node.core.step(5.0, ref_now, 5.0, 0.0, 0.1).wheel_torque_nm
    assert wheel(6.0) - wheel(5.0) == pytest.approx(100.0, rel=1e-12)


def test_a_lower_integrator_limit_clamps_the_integrator_at_once(vcu):
    node, client, ex = vcu
    node.core.integrator = 150.0
    r = set_remote(client, ex, 'integrator_limit_nm', 50.0)
    assert r.successful, r.reason
    assert node.core.integrator == 50.0 and gains(node)[2] == 50.0


NAN, INF = float('nan'), float('inf')


@pytest.mark.parametrize('name, value, reason', [
    ('kp_nm_per_mps', 'fast', "Wrong parameter type, expected 'Type.DOUBLE' got 'Type.STRING'"),
    ('kp_nm_per_mps', True, "Wrong parameter type, expected 'Type.DOUBLE' got 'Type.BOOL'"),
    ('ki_nm_per_m', [1.0, 2.0], "Wrong parameter type, expected 'Type.DOUBLE' got 'Type.DOUBLE_ARRAY'"),
    ('kp_nm_per_mps', -1.0, 'Parameter kp_nm_per_mps out of range Min: 0.0, Max: 1000000.0, value: -1.0'),
    ('ki_nm_per_m', -0.5, 'Parameter ki_nm_per_m out of range'),
    ('integrator_limit_nm', 2e6, 'Parameter integrator_limit_nm out of range'),
    ('kp_nm_per_mps', NAN, 'Parameter kp_nm_per_mps out of range'),
    ('kp_nm_per_mps', INF, 'Parameter kp_nm_per_mps out of range'),
    # within rclpy's 1e-6 relative edge tolerance: rclpy lets it through, the node's check does not
    ('kp_nm_per_mps', 1_000_000.5, 'kp_nm_per_mps: expected a finite number in [0, 1e+06], got 1000000.5; kept 150.0'),
    ('integrator_limit_nm', 0.0, 'ki_nm_per_m = 30 has no effect with integrator_limit_nm = 0'),
    ('strategy', 'ass', 'Trying to set a read-only parameter: strategy.'),
    ('beta', 0.7, 'Trying to set a read-only parameter: beta.'),
    ('beta', 1.5, 'Trying to set a read-only parameter: beta.'),
    ('feedforward', False, 'Trying to set a read-only parameter: feedforward.'),
    ('front_motor.ra_ohm', 0.05, 'Trying to set a read-only parameter: front_motor.ra_ohm.'),
    ('vehicle.mass_kg', 900.0, 'Trying to set a read-only parameter: vehicle.mass_kg.'),
    ('kp', 1.0, 'Invalid access to undeclared parameter(s)'),   # rclpy 7.1 lists no name here
], ids=['string', 'bool', 'array', 'negative_kp', 'negative_ki', 'limit_above_range', 'nan', 'inf',
        'just_above_range', 'cross_field_ki_without_limit', 'read_only_strategy', 'read_only_beta',
        'read_only_beta_out_of_range', 'read_only_feedforward', 'read_only_motor_key', 'read_only_vehicle_key',
        'undeclared'])
def test_a_bad_set_is_refused_with_the_reason_and_the_old_value_kept(vcu, name, value, reason):
    node, client, ex = vcu
    before = {n: node.get_parameter(n).value for n in (*GAINS, 'strategy', 'beta', 'feedforward',
                                                       'front_motor.ra_ohm', 'vehicle.mass_kg')}
    core_before = gains(node)
    r = set_remote(client, ex, name, value)
    assert not r.successful
    assert reason in r.reason, r.reason
    for n, v in before.items():                                    # nothing changed, here or remotely
        assert node.get_parameter(n).value == v
    assert remote_value(client, ex, 'kp_nm_per_mps') == 150.0
    assert gains(node) == core_before == (150.0, 30.0, 200.0)


def test_an_atomic_set_is_refused_whole(vcu):
    node, client, ex = vcu
    r = done(ex, client.set_parameters_atomically([Parameter('kp_nm_per_mps', value=120.0),
                                                   Parameter('ki_nm_per_m', value=-1.0)])).result
    assert not r.successful and 'ki_nm_per_m out of range' in r.reason
    assert gains(node) == (150.0, 30.0, 200.0)
    # a combination the cross-field rule allows when set together
    r = done(ex, client.set_parameters_atomically([Parameter('ki_nm_per_m', value=0.0),
                                                   Parameter('integrator_limit_nm', value=0.0)])).result
    assert r.successful, r.reason
    assert gains(node) == (150.0, 0.0, 0.0)


def _out_of_range(d):
    """A value just outside a descriptor's range, beyond rclpy's edge tolerance."""
    if d.floating_point_range:
        r = d.floating_point_range[0]
        return float(r.to_value) * 1.01 + 1.0
    r = d.integer_range[0]
    return int(r.to_value) + 1


@pytest.mark.parametrize('factory', [VcuNode, MotorSimNode, VehicleSimNode, LossAccountantNode, CyclePlayer],
                         ids=['vcu', 'motor_sim', 'vehicle_sim', 'loss_accountant', 'cycle_player'])
def test_no_parameter_of_any_node_can_be_set_outside_its_declared_range(ros, factory):
    ctx, _, _ = ros
    node = factory(context=ctx)
    try:
        ranged = {n: d for n, d in node._descriptors.items() if d.floating_point_range or d.integer_range}
        assert len(ranged) >= 3
        for name, d in ranged.items():
            old = node.get_parameter(name).value
            r = node.set_parameters([Parameter(name, value=_out_of_range(d))])[0]
            assert not r.successful, name
            assert ('out of range' in r.reason) or ('read-only' in r.reason), (name, r.reason)
            assert node.get_parameter(name).value == old
    finally:
        node.destroy_node()


@pytest.mark.parametrize('factory, overrides, error, words', [
    (VcuNode, {'beta': 1.5}, InvalidParameterValueException, 'Parameter beta out of range Min: 0.0, Max: 1.0, value: 1.5'),
    (VcuNode, {'beta': -0.1}, InvalidParameterValueException, 'Parameter beta out of range'),
    (VcuNode, {'kp_nm_per_mps': -10.0}, InvalidParameterValueException, 'Parameter kp_nm_per_mps out of range'),
    (VcuNode, {'strategy': 'fastest'}, ValueError, "unknown strategy 'fastest'"),
    (CyclePlayer, {'dt_s': 0.0}, InvalidParameterValueException, 'Parameter dt_s out of range'),
    (CyclePlayer, {'dt_s': -0.1}, InvalidParameterValueException, 'Parameter dt_s out of range'),
    (CyclePlayer, {'cycle': 'udds2'}, ValueError, "unknown cycle 'udds2'"),
    (MotorSimNode, {'motor.pole_pairs': 0}, InvalidParameterValueException, 'Parameter motor.pole_pairs out of range'),
    (MotorSimNode, {'motor.ra_ohm': -0.031}, InvalidParameterValueException, 'Parameter motor.ra_ohm out of range'),
    # 0 is rclpy's closed edge of (0, 10]: the core schema refuses it
    (MotorSimNode, {'motor.ra_ohm': 0.0}, ParameterError, "'motor.ra_ohm': expected a number in (0, 10], got 0.0"),
    (MotorSimNode, {'motor.ra_ohm': 'low'}, InvalidParameterTypeException,
     "Trying to set parameter 'motor.ra_ohm' to 'low' of type 'STRING', expecting type 'DOUBLE'"),
    (MotorSimNode, {'motor_params': 'pmsm9'}, ParameterError, "unknown motor 'pmsm9' (built-in: pmsm1, pmsm2;"),
    (VehicleSimNode, {'vehicle.regen_share': 1.5}, InvalidParameterValueException, 'Parameter vehicle.regen_share out of range'),
    (VehicleSimNode, {'battery.internal_resistance_ohm': -0.018}, InvalidParameterValueException,
     'Parameter battery.internal_resistance_ohm out of range'),
], ids=['beta_above_1', 'beta_below_0', 'negative_gain', 'unknown_strategy', 'zero_step', 'negative_step',
        'unknown_cycle', 'zero_pole_pairs', 'negative_resistance', 'zero_resistance', 'resistance_not_a_number',
        'unknown_motor', 'regen_share_above_1', 'negative_battery_resistance'])
def test_a_node_refuses_to_start_on_a_bad_parameter(ros, factory, overrides, error, words):
    ctx, _, _ = ros
    with pytest.raises(error) as exc:
        factory(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])
    assert words in str(exc.value), str(exc.value)


def test_a_node_refuses_a_bad_params_file_with_file_line_and_key(ros, tmp_path):
    ctx, _, _ = ros
    path = tmp_path / 'motor.yaml'
    path.write_text('/**:\n  ros__parameters:\n    motor:\n      ra_ohm: 0.03\n      pole_pairz: 23\n')
    with pytest.raises(ParameterError) as exc:
        MotorSimNode(context=ctx, parameter_overrides=[Parameter('motor_params', value=str(path))])
    assert str(exc.value).startswith(f"{path}:5: unknown key 'motor.pole_pairz' (did you mean 'pole_pairs'?")


def test_the_installed_node_exits_with_one_line_naming_the_parameter(domains, tmp_path):
    env = domains.set(domains.next_id())
    ev = Path(sys.executable).parent / 'ev'
    bad = tmp_path / 'pmsm.yaml'
    bad.write_text('/**:\n  ros__parameters:\n    motor:\n      ra_ohm: -1\n')
    for args, words in [
        (['-p', 'motor.ra_ohm:=0.0'], "'motor.ra_ohm': expected a number in (0, 10], got 0.0"),
        (['-p', f'motor_params:={bad}'], f"{bad}:4: 'motor.ra_ohm': expected a number in (0, 10], got -1 (armature resistance R_a)"),
    ]:
        r = subprocess.run([str(ev), 'node', 'ev_motor_sim', 'motor_sim', '--ros-args', *args],
                           capture_output=True, text=True, env=env, timeout=60)
        assert r.returncode != 0, r.stderr
        assert words in r.stderr, r.stderr
