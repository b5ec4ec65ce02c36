"""Bad parameter files, bad cycle files and bad CLI arguments: each is refused with a message that
names the file, the line (where there is one), the key or column and what is allowed."""
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ev_core.cycles import CycleError, load_cycle
from ev_core.params import ParameterError, load_battery, load_motor, load_vehicle
from ev_core.split import parse_strategy

MOTOR = """\
# a user's motor file
/**:
  ros__parameters:
    motor:
      name: my_motor
      pole_pairs: 23
      ra_ohm: 0.031
      max_torque_nm: 80.0
"""
LINE = {'pole_pairs': 6, 'ra_ohm': 7, 'max_torque_nm': 8}


def write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_a_good_partial_motor_file_loads(tmp_path):
    p = load_motor(write(tmp_path, 'motor.yaml', MOTOR))
    assert (p.name, p.pole_pairs, p.ra_ohm, p.max_torque_nm) == ('my_motor', 23, 0.031, 80.0)
    assert p.psi_f_wb == 0.0204                      # keys not given keep PMSM #1's values


@pytest.mark.parametrize('key, value, allowed', [
    ('ra_ohm', 'abc', 'a number in (0, 10]'),
    ('ra_ohm', '.nan', 'a number in (0, 10]'),
    ('ra_ohm', '.inf', 'a number in (0, 10]'),
    ('ra_ohm', '-0.031', 'a number in (0, 10]'),
    ('ra_ohm', '0', 'a number in (0, 10]'),
    ('ra_ohm', 'true', 'a number in (0, 10]'),
    ('pole_pairs', '0', 'an integer in [1, 200]'),
    ('pole_pairs', '2.5', 'an integer in [1, 200]'),
    ('max_torque_nm', '0', 'a number in (0, 100000]'),
    ('max_torque_nm', '-80', 'a number in (0, 100000]'),
], ids=['non_numeric', 'nan', 'inf', 'negative_resistance', 'zero_resistance', 'bool',
        'zero_pole_pairs', 'fractional_pole_pairs', 'zero_max_torque', 'negative_max_torque'])
def test_bad_motor_value_names_file_line_key_and_range(tmp_path, key, value, allowed):
    text = re.sub(rf'^(\s+{key}): .*$', rf'\1: {value}', MOTOR, flags=re.M)
    path = write(tmp_path, 'motor.yaml', text)
    with pytest.raises(ParameterError) as exc:
        load_motor(path)
    msg = str(exc.value)
    assert msg.startswith(f'{path}:{LINE[key]}: ')
    assert f"'motor.{key}'" in msg
    assert f'expected {allowed}' in msg


def test_unknown_key_names_it_and_the_allowed_keys(tmp_path):
    path = write(tmp_path, 'motor.yaml', MOTOR.replace('ra_ohm:', 'ra_ohmm:'))
    with pytest.raises(ParameterError) as exc:
        load_motor(path)
    msg = str(exc.value)
    assert msg.startswith(f'{path}:7: ')
    assert "unknown key 'motor.ra_ohmm'" in msg
    assert 'allowed keys: ' in msg and 'ra_ohm,' in msg and 'psi_f_wb' in msg


def test_missing_section(tmp_path):
    path = write(tmp_path, 'motor.yaml', MOTOR.replace('motor:', 'motors:'))
    with pytest.raises(ParameterError, match=re.escape(f"{path}: no 'motor' section")):
        load_motor(path)


def test_invalid_yaml_names_the_line(tmp_path):
    path = write(tmp_path, 'motor.yaml', MOTOR.replace('ra_ohm: 0.031', 'ra_ohm: [0.031'))
    with pytest.raises(ParameterError) as exc:
        load_motor(path)
    msg = str(exc.value)
    assert re.match(rf'{re.escape(str(path))}:(7|8): invalid YAML', msg), msg


def test_missing_file(tmp_path):
    path = tmp_path / 'nowhere.yaml'
    with pytest.raises(ParameterError, match=re.escape(f'{path}: parameter file not found')):
        load_motor(path)


def test_unknown_builtin_motor_lists_the_motors():
    with pytest.raises(ParameterError) as exc:
        load_motor('pmsm9')
    msg = str(exc.value)
    assert "unknown motor 'pmsm9'" in msg
    assert 'built-in: pmsm1, pmsm2;' in msg           # not the battery/inverter/vehicle files


@pytest.mark.parametrize('loader, section, key, value, allowed', [
    (load_vehicle, 'vehicle', 'regen_share', '1.5', 'a number in [0, 1]'),
    (load_battery, 'battery', 'internal_resistance_ohm', '-0.018', 'a number in (0, 100]'),
])
def test_other_sections_are_checked_the_same_way(tmp_path, loader, section, key, value, allowed):
    path = write(tmp_path, f'{section}.yaml', f'/**:\n  ros__parameters:\n    {section}:\n      {key}: {value}\n')
    with pytest.raises(ParameterError) as exc:
        loader(path)
    msg = str(exc.value)
    assert msg.startswith(f'{path}:4: ') and f"'{section}.{key}'" in msg and f'expected {allowed}' in msg


# --------------------------------------------------------------------------------------------
# cycle files

GOOD_CSV = 'time_s,speed_mps\n0,0\n1,1\n2,2\n'


@pytest.mark.parametrize('text, line, words', [
    ('', None, 'empty cycle file'),
    ('\n# only a comment\n', None, 'empty cycle file'),
    ('time_s,speed_mps\n', 1, 'needs at least two data rows'),
    ('time_s,speed_mps\n0,0\n', 1, 'needs at least two data rows'),
    ('time_s\n0\n1\n', 1, "missing column 'speed_mps'"),
    ('time_s,sped_mps\n0,0\n1,1\n', 1, "missing column 'speed_mps' (header is 'time_s,sped_mps'"),
    ('tiem_s,speed_mps\n0,0\n1,1\n', 1, "missing column 'time_s'"),
    ('time_s,speed_mps\n0,0\n1,x\n2,2\n', 3, "column 'speed_mps': not a number: 'x'"),
    ('# comment\n\ntime_s,speed_mps\n0,0\n1,fast\n', 5, "column 'speed_mps': not a number: 'fast'"),
    ('time_s,speed_mps\n0,0\n1,1,3\n2,2\n', 3, 'expected 2 cells, found 3'),
    ('time_s,speed_mps\n0,0\n1,nan\n2,2\n', 3, "column 'speed_mps': value must be finite, got nan"),
    ('time_s,speed_mps\n0,0\n1,1\n2,inf\n', 4, "column 'speed_mps': value must be finite, got inf"),
    ('time_s,speed_mps,grade\n0,0,0\n1,1,-inf\n', 3, "column 'grade': value must be finite, got -inf"),
    ('time_s,speed_mps\n0,0\n1,-1\n2,2\n', 3, "column 'speed_mps': speed must be >= 0, got -1.0"),
    ('time_s,speed_mps\n0,0\n1,1\n1,2\n', 4, "column 'time_s': time must increase strictly (1.0 then 1.0)"),
    ('time_s,speed_mps\n0,0\n2,1\n1,2\n', 4, "column 'time_s': time must increase strictly (2.0 then 1.0)"),
    ('time_s,speed_mps\n0,0\n1,1\n100,2\n', 4, "column 'time_s': gap of 99 s exceeds the limit of 60 s"),
], ids=['empty', 'comment_only', 'header_only', 'one_row', 'missing_column', 'misspelt_speed',
        'misspelt_time', 'non_numeric', 'line_count_skips_comments', 'extra_cell', 'nan', 'inf',
        'grade_inf', 'negative_speed', 'repeated_time', 'decreasing_time', 'gap_too_large'])
def test_bad_cycle_file_names_file_and_line(tmp_path, text, line, words):
    path = write(tmp_path, 'bad.csv', text)
    with pytest.raises(CycleError) as exc:
        load_cycle(path)
    msg = str(exc.value)
    where = f'{path}:{line}: ' if line else f'{path}: '
    assert msg.startswith(where), msg
    assert words in msg


def test_missing_and_unknown_cycles(tmp_path):
    path = tmp_path / 'nowhere.csv'
    with pytest.raises(CycleError, match=re.escape(f'{path}: cycle file not found')):
        load_cycle(path)
    with pytest.raises(CycleError, match=r"unknown cycle 'udds2' \(built-in: udds, hwfet, nedc"):
        load_cycle('udds2')


def test_a_good_cycle_file_loads_and_the_gap_limit_can_be_lifted(tmp_path):
    c = load_cycle(write(tmp_path, 'ok.csv', GOOD_CSV))
    assert list(c.time_s) == [0, 1, 2] and list(c.speed_mps) == [0, 1, 2] and list(c.grade) == [0, 0, 0]
    c = load_cycle(write(tmp_path, 'gap.csv', 'time_s,speed_mps\n0,0\n100,1\n'), max_gap_s=None)
    assert c.duration_s == 100.0


@pytest.mark.parametrize('text', ['foo', 'beta=1.5', 'beta=-0.1', 'beta=x', 'beta=nan', ''])
def test_bad_strategy_strings(text):
    with pytest.raises(ValueError, match='strategy'):
        parse_strategy(text)


# --------------------------------------------------------------------------------------------
# the ev command


def run_ev(*args):
    env = dict(os.environ, ROS_LOCALHOST_ONLY='1', ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               AMENT_PREFIX_PATH=str(Path(sys.executable).parent.parent))
    ev = Path(sys.executable).parent / 'ev'
    return subprocess.run([str(ev), *args], capture_output=True, text=True, env=env, timeout=60)


def test_cli_refuses_bad_input_with_exit_2_and_one_message(tmp_path):
    bad_csv = write(tmp_path, 'bad.csv', 'time_s,speed_mps\n0,0\n1,-1\n')
    bad_yaml = write(tmp_path, 'motor.yaml', MOTOR.replace('pole_pairs: 23', 'pole_pairs: 0'))
    cases = [
        (['cycle', '--cycle', str(bad_csv), '--json'], f'ev cycle: error: {bad_csv}:3: '),
        (['cycle', '--front', str(bad_yaml), '--json'], f"ev cycle: error: {bad_yaml}:6: 'motor.pole_pairs'"),
        (['split', '--rear', str(bad_yaml), '--torque-nm', '100', '--speed-mps', '8', '--json'],
         f"ev split: error: {bad_yaml}:6: 'motor.pole_pairs'"),
        (['cycle', '--strategy', 'fastest', '--json'], "ev cycle: error: unknown strategy 'fastest'"),
        (['split', '--strategy', 'beta=2', '--torque-nm', '100', '--speed-mps', '8'],
         "ev split: error: strategy 'beta=2': beta must be a number in [0, 1]"),
    ]
    for args, message in cases:
        r = run_ev(*args)
        assert r.returncode == 2, (args, r.stderr)
        assert r.stdout == ''
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(message), (args, r.stderr)


# --------------------------------------------------------------------------------------------
# issue 6, configuration half: more cycle files, parameter files, safe YAML, property tests

@pytest.mark.parametrize('data, line, words', [
    (b'time_s,sped_mps\n0,0\n1,1\n', 1,
     "missing column 'speed_mps' (header is 'time_s,sped_mps'; column 2 'sped_mps': did you mean 'speed_mps'?)"),
    (b'tiem_s,speed_mps\n0,0\n1,1\n', 1, "column 1 'tiem_s': did you mean 'time_s'?"),
    (b'time_s,speed_mps,grad\n0,0,0\n1,1,0\n', 1, "column 3 'grad': unknown column; did you mean 'grade'?"),
    (b'time_s,speed_mps,time_s\n0,0,0\n1,1,1\n', 1, "column 3 'time_s': duplicate column name (also column 1)"),
    (b'time_s,speed_mps\r\n0,0\r\n\r\n# pause\r\n1,-1\r\n', 5, "column 'speed_mps': speed must be >= 0, got -1.0"),
    (b'time_s,speed_mps # units: s, m/s\n0,0 # start\n1,1\n2,nan\n', 4, "column 'speed_mps': value must be finite"),
    (b'time_s,speed_mps\n0,0\n   \n1,x\n', 4, "column 'speed_mps': not a number: 'x'"),
    (b'time_s,speed_mps\n0,0\n1,\n', 3, "column 'speed_mps': not a number: ''"),
    (b'time_s,speed_mps\n0,0\n1,1\n2,\xff\n', 4, 'not a UTF-8 text file (byte 27)'),
    (b'\xef\xbb\xbftime_s,speed_mps\n0,0\n1,inf\n', 3, "column 'speed_mps': value must be finite, got inf"),
    (b'time_s,speed_mps\n0,0\n1,1\n0.5,2\n', 4, "time must increase strictly (1.0 then 0.5)"),
], ids=['misspelt_speed_suggests', 'misspelt_time_suggests', 'misspelt_grade_suggests', 'duplicate_column',
        'crlf_lines_and_comments_counted', 'inline_comments', 'blank_line_with_spaces', 'empty_cell',
        'not_utf8', 'utf8_bom_header', 'time_goes_back'])
def test_more_bad_cycle_files(tmp_path, data, line, words):
    path = tmp_path / 'bad.csv'
    path.write_bytes(data)
    with pytest.raises(CycleError) as exc:
        load_cycle(path)
    msg = str(exc.value)
    assert msg.startswith(f'{path}:{line}: '), msg
    assert words in msg, msg


def test_gap_limit_is_an_argument(tmp_path):
    path = write(tmp_path, 'c.csv', 'time_s,speed_mps\n0,0\n1,1\n2.5,1\n')
    assert load_cycle(path).duration_s == 2.5                       # default limit 60 s
    with pytest.raises(CycleError, match=re.escape(f"{path}:4: column 'time_s': gap of 1.5 s exceeds the limit of 1 s")):
        load_cycle(path, max_gap_s=1.0)
    for bad in (0, -1.0, float('nan'), float('inf'), 'x', True):
        with pytest.raises(CycleError, match='max_gap_s must be a positive number of seconds or None'):
            load_cycle(path, max_gap_s=bad)


@pytest.mark.parametrize('text, line, words', [
    ('time_s,speed_mps\n-1e308,0\n1e308,1\n', 3, 'time span from -1e+308 to 1e+308 is too large'),
    ('time_s,speed_mps\n-1e16,0\n0.5,1\n1.0,1\n', 4, 'time step too small for the magnitude of the times (0.5 then 1.0)'),
], ids=['time_span_overflows', 'times_collapse_when_shifted'])
def test_times_that_fail_only_when_counted_from_the_start(tmp_path, text, line, words):
    path = write(tmp_path, 'c.csv', text)
    with pytest.raises(CycleError) as exc:
        load_cycle(path, max_gap_s=None)
    assert str(exc.value).startswith(f'{path}:{line}: ') and words in str(exc.value), str(exc.value)


def test_a_directory_and_an_unknown_builtin_with_a_suggestion(tmp_path):
    with pytest.raises(CycleError, match=re.escape(f'{tmp_path}: is a directory, not a cycle file')):
        load_cycle(tmp_path)
    with pytest.raises(CycleError, match=re.escape("unknown cycle 'hwfett' (built-in: udds, hwfet, nedc; "
                                                   "or a path to a CSV file; did you mean 'hwfet'?)")):
        load_cycle('hwfett')


N_BIG = 1_000_000


@pytest.fixture(scope='module')
def big_csv(tmp_path_factory):
    """1e6 rows at 0.1 s (27.8 h), 3 columns, as a logger would write them (17 MB)."""
    path = tmp_path_factory.mktemp('big') / 'big.csv'
    speeds = [(i % 300) / 10 for i in range(N_BIG)]
    path.write_text('time_s,speed_mps,grade\n' +
                    '\n'.join(f'{i / 10},{v},0.01' for i, v in enumerate(speeds)) + '\n')
    return path


def test_a_million_rows_load_in_little_time_and_memory(big_csv):
    # in a fresh process: peak resident memory above the process after import, wall and CPU time
    code = (
        'import json, resource, sys, time\n'
        'from ev_core.cycles import load_cycle\n'
        'rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss\n'
        'wall, cpu = time.perf_counter(), time.process_time()\n'
        'c = load_cycle(sys.argv[1])\n'
        'wall, cpu = time.perf_counter() - wall, time.process_time() - cpu\n'
        'rss = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss0) / 1024\n'
        'print(json.dumps(dict(n=len(c.time_s), t_end=float(c.time_s[-1]), v299=float(c.speed_mps[299]),\n'
        '      v300=float(c.speed_mps[300]), grade=sorted(set(c.grade.tolist())), wall=wall, cpu=cpu, mb=rss)))\n')
    r = subprocess.run([sys.executable, '-c', code, str(big_csv)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    import json
    m = json.loads(r.stdout)
    assert m['n'] == N_BIG and m['t_end'] == pytest.approx((N_BIG - 1) / 10)
    assert (m['v299'], m['v300'], m['grade']) == (29.9, 0.0, [0.01])
    # measured: 0.3-0.8 s wall, 0.3 s CPU, +49 MB peak (the three result columns are 24 MB); the
    # former per-line Python parse took 2.3 s and +535 MB
    assert m['mb'] < 100, m
    assert m['cpu'] < 1.5 and m['wall'] < 5.0, m


def test_a_bad_cell_deep_in_a_big_file_is_found_on_its_line(tmp_path):
    n = 200_000
    rows = [f'{i},{i % 30}' for i in range(n)]
    rows[150_000] = '150000,12..5'
    path = write(tmp_path, 'big.csv', '# logger v2\ntime_s,speed_mps\n' + '\n'.join(rows) + '\n')
    with pytest.raises(CycleError, match=re.escape(f"{path}:150003: column 'speed_mps': not a number: '12..5'")):
        load_cycle(path, max_gap_s=None)


# ---- parameter files

def ros_file(tmp_path, body, section='motor', name='p.yaml'):
    return write(tmp_path, name, f'/**:\n  ros__parameters:\n    {section}:\n' + body)


@pytest.mark.parametrize('body, line, words', [
    ('      ra_ohm: [0.031]\n', 4, "'motor.ra_ohm': expected a number in (0, 10], got [0.031]"),
    ('      ra_ohm: {v: 1}\n', 4, "'motor.ra_ohm': expected a number in (0, 10], got {'v': 1}"),
    ('      ra_ohm: null\n', 4, "'motor.ra_ohm': expected a number in (0, 10], got None"),
    ('      ra_ohm: 2020-01-01\n', 4, "'motor.ra_ohm': expected a number in (0, 10], got datetime.date(2020, 1, 1)"),
    ('      ra_ohm: ' + '9' * 400 + '\n', 4, "'motor.ra_ohm': expected a number in (0, 10], got 99999"),
    ('      pole_pairs: ' + '9' * 400 + '\n', 4, "'motor.pole_pairs': expected an integer in [1, 200], got 999"),
    ('      pole_pairs: .nan\n', 4, "'motor.pole_pairs': expected an integer in [1, 200], got nan"),
    ('      pole_pairs: "23"\n', 4, "'motor.pole_pairs': expected an integer in [1, 200], got '23'"),
    ('      name: 12\n', 4, "'motor.name': expected a string, got 12"),
    ('      name: ""\n', 4, "'motor.name': expected a string, got ''"),
    ('      ld_h: 7.6e-5\n      psi_f: 0.02\n', 5, "unknown key 'motor.psi_f' (did you mean 'psi_f_wb'? allowed keys: "),
    ('      ra_ohm: 0.02\n      ra_ohm: 0.03\n', 5, "duplicate key 'motor.ra_ohm' (first at line 4;"),
    ('      ra_ohm: 0.02\n     lq_h: 1\n', 5, 'invalid YAML'),
    ('\tra_ohm: 0.02\n', 4, "invalid YAML: found character '\\t' that cannot start any token"),
    ('      ra_ohm: "0.02\n', 5, 'invalid YAML'),
    ('      ra_ohm: !!python/object/apply:os.system ["echo owned"]\n', 4,
     "invalid YAML: could not determine a constructor for the tag 'tag:yaml.org,2002:python/object/apply:os.system'"),
], ids=['list', 'mapping', 'null', 'date', 'huge_float', 'huge_int', 'nan_int', 'quoted_int', 'name_not_string',
        'name_empty', 'unknown_key_suggests', 'duplicate_key', 'bad_indent', 'tab', 'unclosed_quote',
        'python_tag_refused'])
def test_more_bad_parameter_files(tmp_path, body, line, words):
    path = ros_file(tmp_path, body)
    with pytest.raises(ParameterError) as exc:
        load_motor(path)
    msg = str(exc.value)
    assert msg.startswith(f'{path}:{line}: '), msg
    assert words in msg, msg
    assert len(msg) < 400                            # a huge value is shown shortened


def test_yaml_is_loaded_safely_no_python_object_is_built(tmp_path):
    marker = tmp_path / 'owned'
    path = ros_file(tmp_path, f'      ra_ohm: !!python/object/apply:os.system ["touch {marker}"]\n')
    with pytest.raises(ParameterError, match='could not determine a constructor'):
        load_motor(path)
    assert not marker.exists()                       # (tests/test_security.py scans the sources)


@pytest.mark.parametrize('text, line, words', [
    ('', None, "empty parameter file (expected '/**:' then 'ros__parameters:' then 'motor:'"),
    ('# nothing here\n', None, 'empty parameter file'),
    ('motor:\n  ra_ohm: 0.02\n', 1, "not a ROS 2 parameter file: no '<node>: ros__parameters:' (top-level keys: motor;"),
    ('/**:\n  motor:\n    ra_ohm: 0.02\n', 1, "not a ROS 2 parameter file: no '<node>: ros__parameters:'"),
    ('- ra_ohm: 0.02\n', 1, 'not a ROS 2 parameter file: the top level is a list, not a mapping'),
    ('just text\n', 1, 'not a ROS 2 parameter file: the top level is a str, not a mapping'),
    ('/**:\n  ros__parameters:\n    motor:\n', 3, "'motor' must be a mapping of keys to values, got None"),
    ('/**:\n  ros__parameters:\n    motor: 0.02\n', 3, "'motor' must be a mapping of keys to values, got 0.02"),
    ('/**:\n  ros__parameters:\n    moter:\n      ra_ohm: 0.02\n', None,
     "no 'motor' section (expected '/**: ros__parameters: motor: ...'; found: moter; "
     "is 'moter' a misspelling of 'motor'?)"),
    ('/**:\n  ros__parameters:\n    a: 1\n---\n/**:\n  ros__parameters:\n    b: 1\n', 4,
     'invalid YAML: found another document (expected a single document in the stream)'),
], ids=['empty', 'comment_only', 'plain_mapping', 'no_ros__parameters', 'list', 'scalar', 'empty_section',
        'section_not_a_mapping', 'misspelt_section', 'two_documents'])
def test_parameter_file_not_in_ros_form(tmp_path, text, line, words):
    path = write(tmp_path, 'p.yaml', text)
    with pytest.raises(ParameterError) as exc:
        load_motor(path)
    msg = str(exc.value)
    assert msg.startswith(f'{path}:{line}: ' if line else f'{path}: '), msg
    assert words in msg, msg


def test_a_node_named_file_section_loads(tmp_path):
    # ROS files may name the node instead of '/**'
    path = write(tmp_path, 'p.yaml', 'motor_rl:\n  ros__parameters:\n    motor:\n      ra_ohm: 0.05\n')
    assert load_motor(path).ra_ohm == 0.05


@pytest.mark.parametrize('call, words', [
    (lambda: load_motor('pmsm3'), "unknown motor 'pmsm3' (built-in: pmsm1, pmsm2; did you mean 'pmsm2'? or give a path"),
    (lambda: load_motor('bogus'), "unknown motor 'bogus' (built-in: pmsm1, pmsm2; or give a path"),
    (lambda: load_vehicle('vehicel'), "unknown vehicle 'vehicel' (built-in: vehicle; did you mean 'vehicle'?"),
    (lambda: load_motor('vehicle'), "no 'motor' section"),
    (lambda: __import__('ev_core.params', fromlist=['build']).build('motr', {}),
     "unknown parameter section 'motr' (did you mean 'motor'? sections: motor, inverter, vehicle, battery)"),
    (lambda: __import__('ev_core.params', fromlist=['build']).build('motor', [1, 2]),
     "'motor' must be a mapping of keys to values, got [1, 2]"),
], ids=['unknown_motor_suggests', 'unknown_motor_no_match', 'unknown_vehicle_suggests', 'wrong_section_file',
        'unknown_section', 'values_not_a_mapping'])
def test_unknown_names_list_the_available_ones(call, words):
    with pytest.raises(ParameterError) as exc:
        call()
    assert words in str(exc.value), str(exc.value)


# ---- property-based: any input either loads into something valid or is refused with a message

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from ev_core import params as P  # noqa: E402

# EV_HYPOTHESIS_EXAMPLES=4000 for a deeper search (passes; 200 keeps the suite fast)
PROPERTY = settings(max_examples=int(os.environ.get('EV_HYPOTHESIS_EXAMPLES', 200)), deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])

_cell = st.one_of(
    st.integers(-5, 200).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.floats(0, 100).map(lambda x: f'{x:.3f}'),
    st.sampled_from(['', ' ', 'x', 'nan', '-inf', '1e999', '-1e308', '1e308', '1_0', '0x10', '"1"', '1,5', '#',
                     '1 # c', '\t2', '+3', '.5', '5.', '-0', '1e-320', '١', '\x00', '\\']),
)
_header = st.one_of(
    st.lists(st.sampled_from(['time_s', 'speed_mps', 'grade', 'time_seconds', 'speed_meters_per_second',
                              'tiem_s', 'sped_mps', 'grad', 'x', '', 'Time_S', ' speed_mps ']),
             min_size=1, max_size=4).map(','.join),
    st.just('time_s,speed_mps'), st.just('time_s,speed_mps,grade'))
_line = st.one_of(st.lists(_cell, min_size=1, max_size=4).map(','.join),
                  st.sampled_from(['', '  ', '# comment', '  # indented comment']), st.text(max_size=12))


@st.composite
def _near_valid_csv(draw):
    """A valid cycle file (increasing times, speeds >= 0), then up to three random defects or
    harmless changes (comments, blank lines): about half of these load."""
    grade = draw(st.booleans())
    n = draw(st.integers(2, 12))
    t0 = draw(st.floats(-1e3, 1e3))
    dts = draw(st.lists(st.floats(1e-3, 100), min_size=n, max_size=n))
    times = list(np.cumsum([t0] + dts))[1:]
    rows = [[repr(float(ti)), repr(draw(st.floats(0, 50)))] + ([repr(draw(st.floats(-0.3, 0.3)))] if grade else [])
            for ti in times]
    lines = [','.join(r) for r in rows]
    for _ in range(draw(st.integers(0, 3))):
        kind = draw(st.sampled_from(['cell', 'comment', 'blank', 'drop_cell', 'swap', 'duplicate', 'delete']))
        if not lines and kind != 'comment':
            continue
        k = draw(st.integers(0, max(len(lines) - 1, 0)))
        if kind == 'cell':
            cells = lines[k].split(',')
            cells[draw(st.integers(0, len(cells) - 1))] = draw(_cell)
            lines[k] = ','.join(cells)
        elif kind == 'comment':
            lines.insert(k, draw(st.sampled_from(['# note', '  # note'])))
        elif kind == 'blank':
            lines.insert(k, draw(st.sampled_from(['', '   '])))
        elif kind == 'drop_cell':
            lines[k] = lines[k].rsplit(',', 1)[0]
        elif kind == 'swap' and k + 1 < len(lines):
            lines[k], lines[k + 1] = lines[k + 1], lines[k]
        elif kind == 'duplicate':
            lines.insert(k, lines[k])
        elif kind == 'delete':
            del lines[k]
    header = draw(st.sampled_from(['time_s,speed_mps', 'time_seconds,speed_meters_per_second', 'Time_s, Speed_mps']))
    header += ',grade' if grade else ''
    nl = draw(st.sampled_from(['\n', '\r\n']))
    return nl.join([header] + lines) + draw(st.sampled_from(['', nl]))


_csv_text = st.one_of(
    _near_valid_csv(), _near_valid_csv(),
    st.builds(lambda pre, h, rows, nl: nl.join(pre + [h] + rows),
              st.lists(st.sampled_from(['', '# c']), max_size=2), _header,
              st.lists(_line, max_size=12), st.sampled_from(['\n', '\r\n', '\r'])),
    st.text(max_size=80))


def _reference_rows(text):
    """An independent reading of the grammar: data lines (text before '#', non-blank) split on ','."""
    lines = text.replace('\r\n', '\n').replace('\r', '\n').split('\n')
    data = [ln.split('#', 1)[0].strip() for ln in lines]
    data = [d for d in data if d]
    return [[float(c) for c in d.split(',')] for d in data[1:]], [h.strip().lower() for h in data[0].split(',')]


@PROPERTY
@given(text=_csv_text, max_gap=st.sampled_from([None, 60.0, 1.0]))
def test_property_any_text_is_a_valid_cycle_or_a_cycle_error(tmp_path_factory, text, max_gap):
    path = tmp_path_factory.mktemp('prop') / 'c.csv'
    path.write_bytes(text.encode('utf-8', 'surrogatepass'))
    try:
        c = load_cycle(path, max_gap_s=max_gap)
    except CycleError as exc:                      # never another exception
        m = re.match(rf'{re.escape(str(path))}(?::(\d+))?: \S', str(exc))
        assert m, str(exc)
        if m.group(1):
            assert 1 <= int(m.group(1)) <= text.count('\n') + text.count('\r') + 1
        return
    t, v, g = c.time_s, c.speed_mps, c.grade
    assert len(t) >= 2 and len(t) == len(v) == len(g)
    assert np.isfinite(t).all() and np.isfinite(v).all() and np.isfinite(g).all()
    assert t[0] == 0 and (np.diff(t) > 0).all() and (v >= 0).all()
    if max_gap is not None:
        assert (np.diff(t) <= max_gap * (1 + 1e-12)).all()
    rows, header = _reference_rows(text)           # the fast path and the grammar agree
    col = {n: j for j, n in reversed(list(enumerate(header)))}
    it = col.get('time_s', col.get('time_seconds'))
    iv = col.get('speed_mps', col.get('speed_meters_per_second'))
    assert [r[iv] for r in rows] == list(v)
    assert [r[it] - rows[0][it] for r in rows] == list(t)


_value = st.one_of(st.none(), st.booleans(), st.integers(), st.integers(-10**400, 10**400),
                   st.floats(allow_nan=True, allow_infinity=True), st.floats(0, 2), st.text(max_size=6),
                   st.lists(st.integers(), max_size=2), st.dictionaries(st.text(max_size=2), st.integers(), max_size=1))


def _values(section):
    keys = st.one_of(st.sampled_from(sorted(P.SCHEMAS[section][1])), st.text(max_size=10))
    return st.dictionaries(keys, _value, max_size=6)


def _assert_valid_or_names_a_key(section, values, call):
    _, schema = P.SCHEMAS[section]
    try:
        obj = call()
    except ParameterError as exc:
        assert any(f"'{section}.{k}'" in str(exc) for k in values), str(exc)
        return str(exc)
    for key, field in schema.items():                 # every field within its schema range
        got = getattr(obj, key)
        assert field.check(got) == got and type(got) is {'float': float, 'int': int, 'str': str}[field.kind]
    for key, value in values.items():                 # and the given values are the ones used
        assert getattr(obj, key) == schema[key].check(value)
    return None


@PROPERTY
@given(section=st.sampled_from(sorted(P.SCHEMAS)), data=st.data())
def test_property_any_values_build_a_valid_set_or_name_the_key(section, data):
    values = data.draw(_values(section))
    _assert_valid_or_names_a_key(section, values, lambda: P.build(section, values))


@PROPERTY
@given(section=st.sampled_from(sorted(P.SCHEMAS)), data=st.data())
def test_property_any_values_in_a_file_load_or_name_file_line_and_key(tmp_path_factory, section, data):
    import yaml
    values = data.draw(_values(section))
    path = tmp_path_factory.mktemp('prop') / 'p.yaml'
    path.write_text(yaml.safe_dump({'/**': {'ros__parameters': {section: values}}}, sort_keys=False))
    msg = _assert_valid_or_names_a_key(section, values, lambda: P.load_section(path, section))
    if msg is not None:
        m = re.match(rf'{re.escape(str(path))}:(\d+): ', msg)
        assert m, msg
        text = path.read_text().split('\n')
        assert 4 <= int(m.group(1)) <= len(text)
