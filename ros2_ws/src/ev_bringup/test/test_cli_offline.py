"""The offline verbs of the ``ev`` command (split, cycle): JSON output that adds up, and the text
tables. Runs the CLI in-process (``ev_bringup.cli.main``); exit codes and stderr of the real
console script are covered in ev_core/test/test_bad_input.py."""
import json

import numpy as np
import pytest

from ev_bringup.cli import main
from ev_core.cycles import load_cycle
from ev_core.drivetrain import Drivetrain, MotorDrive
from ev_core.engine import DRIVE_KEYS, run_cycle
from ev_core.params import load_battery, load_inverter, load_motor, load_vehicle

CYCLE_ENERGY_KEYS = ('pmsm_copper', 'pmsm_iron', 'pmsm_friction', 'inverter_conduction',
                     'inverter_dead_time', 'inverter_switching', 'battery', 'total_loss',
                     'wheel_work', 'battery_chemical')


@pytest.fixture
def ev(capsys):
    """ev(*args) -> stdout; asserts exit status 0 and nothing on stderr."""
    def call(*args):
        code = main(list(args))
        out, err = capsys.readouterr()
        assert code == 0 and err == '', err
        return out
    return call


def split_json(ev, strategy):
    out = ev('split', '--front', 'pmsm1', '--rear', 'pmsm2', '--torque-nm', '120', '--speed-mps', '8',
             '--strategy', strategy, '--json')
    return json.loads(out)              # the whole output is one JSON object


@pytest.mark.parametrize('strategy, front_each, rear_each', [
    ('elrs', None, None), ('ass', 30.0, 30.0), ('beta=0.3', 18.0, 42.0)])
def test_split_json_adds_up(ev, strategy, front_each, rear_each):
    s = split_json(ev, strategy)
    assert s['strategy'] == strategy and s['torque_nm'] == 120.0 and s['speed_mps'] == 8.0
    assert s['speed_radps'] == pytest.approx(32.0, rel=1e-15)           # 8 m/s / 0.25 m
    motors = s['motors']
    assert list(motors) == ['fl', 'fr', 'rl', 'rr']
    assert [m['motor'] for m in motors.values()] == ['pmsm1', 'pmsm1', 'pmsm2', 'pmsm2']
    tq = {k: m['torque_nm'] for k, m in motors.items()}
    assert sum(tq.values()) == pytest.approx(120.0, abs=1e-9)
    assert s['unmet_torque_nm'] == pytest.approx(0.0, abs=1e-9)
    assert s['beta'] == pytest.approx((tq['fl'] + tq['fr']) / 120.0, rel=1e-12)
    if front_each is not None:
        assert [tq['fl'], tq['fr'], tq['rl'], tq['rr']] == pytest.approx([front_each, front_each, rear_each, rear_each], rel=1e-12)
    inverter = load_inverter()
    for m in motors.values():
        lw = m['loss_w']
        assert set(lw) == set(DRIVE_KEYS) | {'total'}
        assert lw['total'] == pytest.approx(sum(lw[k] for k in DRIVE_KEYS), rel=1e-12)
        # the components are the model's at that torque and speed
        b = MotorDrive(load_motor(m['motor']), inverter).breakdown(m['torque_nm'], 32.0)
        want = (b.copper_w, b.iron_w, b.friction_w, b.conduction_w, b.dead_time_w, b.switching_w)
        assert [lw[k] for k in DRIVE_KEYS] == pytest.approx([float(x) for x in want], rel=1e-12)
        assert m['torque_limit_nm'] == pytest.approx({'pmsm1': 2000.0, 'pmsm2': 2500.0}[m['motor']] / 32.0, rel=1e-15)
    assert s['total_loss_w'] == pytest.approx(sum(m['loss_w']['total'] for m in motors.values()), rel=1e-12)


def test_elrs_split_has_equal_loss_rates_and_the_least_loss(ev):
    elrs, ass, fixed = (split_json(ev, s) for s in ('elrs', 'ass', 'beta=0.3'))
    rates = [m['loss_rate_w_per_nm'] for m in elrs['motors'].values()]
    assert max(rates) - min(rates) <= 1e-6
    assert 0.2 < elrs['beta'] < 0.35                     # PMSM #2 carries most of it
    assert elrs['total_loss_w'] < fixed['total_loss_w'] < ass['total_loss_w']


def test_cycle_json_energy_by_component(ev):
    out = json.loads(ev('cycle', '--json'))
    e = out['energy_j']
    assert set(CYCLE_ENERGY_KEYS) <= set(e)
    assert (out['cycle'], out['strategy'], out['front'], out['rear'], out['speed_scale'], out['dt_s']) == \
        ('udds', 'elrs', 'pmsm1', 'pmsm2', 0.5, 0.1)
    assert e['total_loss'] == pytest.approx(sum(e[k] for k in DRIVE_KEYS) + e['battery'], rel=1e-12)
    assert e['battery_chemical'] == pytest.approx(e['wheel_work'] + e['total_loss'], rel=1e-9)
    assert 0.0 < out['mean_beta'] < 0.5
    assert sum(out['loss_share'].values()) == pytest.approx(1.0, rel=1e-12)
    # the numbers are the engine's
    dt = Drivetrain.four_wheel(load_motor('pmsm1'), load_motor('pmsm2'), load_inverter())
    res = run_cycle(load_cycle('udds').scaled(0.5), dt, load_vehicle(), load_battery(), 'elrs', 0.1)
    assert {k: e[k] for k in CYCLE_ENERGY_KEYS} == pytest.approx({k: res.energy_j[k] for k in CYCLE_ENERGY_KEYS}, rel=1e-12)
    assert out['mean_beta'] == pytest.approx(res.mean_beta, rel=1e-12)


def test_cycle_options_reach_the_engine(ev, tmp_path):
    ass = json.loads(ev('cycle', '--strategy', 'ass', '--cycle', 'hwfet', '--dt', '1', '--json'))
    assert (ass['cycle'], ass['strategy'], ass['dt_s'], ass['steps']) == ('hwfet', 'ass', 1.0, 765)
    assert ass['mean_beta'] == pytest.approx(0.5, abs=1e-12)
    csv = tmp_path / 'ts.csv'
    out = json.loads(ev('cycle', '--front', 'pmsm2', '--speed-scale', '0.4', '--json', '--timeseries-csv', str(csv)))
    assert out['front'] == 'pmsm2' and out['speed_scale'] == 0.4
    data = np.genfromtxt(csv, delimiter=',', names=True)
    assert data.size == out['steps']
    assert np.sum(data['total_loss_w']) * 0.1 == pytest.approx(out['energy_j']['total_loss'], rel=1e-8)


def test_text_mode_prints_tables(ev):
    text = ev('cycle')
    summary = json.loads(ev('cycle', '--json'))
    lines = text.splitlines()
    assert lines[0].startswith('udds x 0.5, dt 0.1 s, front pmsm1, rear pmsm2: 1369 s, 5.99')
    assert lines[1].split() == ['energy', '[kJ]', 'elrs']
    rows = {ln[:24].strip(): ln[24:].split() for ln in lines[3:]}
    for title in ('PMSM copper', 'PMSM iron', 'PMSM friction', 'PMSM total', 'Inverter conduction',
                  'Inverter dead time', 'Inverter switching', 'Inverter total', 'Battery ohmic',
                  'Total drivetrain loss', 'Wheel work (motors)', 'Battery chemical', 'Friction brake'):
        assert title in rows
    assert float(rows['Total drivetrain loss'][0]) == pytest.approx(summary['energy_j']['total_loss'] / 1e3, abs=0.006)
    assert float(rows['mean beta (front share)'][0]) == pytest.approx(summary['mean_beta'], abs=6e-4)

    text = ev('split', '--torque-nm', '120', '--speed-mps', '8')
    lines = text.splitlines()
    assert lines[0].startswith('elrs: 120 N m at 8 m/s -> beta = 0.27')
    assert lines[1].split()[:3] == ['drive', 'motor', 'torque']
    assert [ln.split()[:2] for ln in lines[2:]] == [['fl', 'pmsm1'], ['fr', 'pmsm1'], ['rl', 'pmsm2'], ['rr', 'pmsm2']]
    assert sum(float(ln.split()[2]) for ln in lines[2:]) == pytest.approx(120.0, abs=0.003)


@pytest.mark.parametrize('param, message', [
    ('vehicle_sim:motor_timeout_s=0.3', "expected NODE:NAME:=VALUE"),
    ('vehicle:motor_timeout_s:=0.3', "parameters for 'vehicle': no such node in the graph (nodes: cycle_player, vcu, "),
    ('vcu:kp_nm_per_mps:=[1, 2]', 'value must be a number, true/false or text'),
])
def test_run_refuses_a_bad_param_before_starting_anything(capsys, param, message):
    assert main(['run', '-p', param]) == 2
    out, err = capsys.readouterr()
    assert out == '' and message in err and err.count('\n') == 1, err
