"""The security facts the README's threat model states: no input reaches a shell, YAML is only
loaded safely, and the DDS in the PyPI wheels has no security plugins (SROS2 cannot be enforced)."""
import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SKIP = ('build', 'install', 'log', '.venv', '__pycache__')


def sources():
    files = [p for top in ('ros2_ws', 'bench', 'tests') for p in (REPO / top).rglob('*.py')
             if not any(part in SKIP for part in p.relative_to(REPO).parts)]
    assert len(files) > 40
    return [(p, p.read_text()) for p in files if p.name != 'test_security.py']


def test_no_input_is_ever_passed_to_a_shell():
    shell = re.compile(r'shell\s*=\s*True|os\.system\(|os\.popen\(|subprocess\.getoutput|subprocess\.getstatusoutput'
                       r'|pexpect\.run\(|commands\.getoutput')
    hits = [f'{p.relative_to(REPO)}:{text[:m.start()].count(chr(10)) + 1}'
            for p, text in sources() for m in shell.finditer(text)]
    assert hits == []


def test_yaml_is_only_loaded_safely():
    # only yaml.safe_load and yaml.compose/SafeLoader: no loader that can build Python objects
    unsafe = re.compile(r'yaml\.(load|load_all|unsafe_load|full_load)\(|yaml\.(UnsafeLoader|FullLoader|Loader)\b')
    hits = [f'{p.relative_to(REPO)}:{text[:m.start()].count(chr(10)) + 1}: {m.group(0)}'
            for p, text in sources() for m in unsafe.finditer(text)]
    assert hits == []


def test_dds_security_cannot_be_enforced_with_the_wheels(domains, tmp_path):
    """rcl finds the enclave, then rmw_fastrtps refuses: the wheels' Fast DDS 2.14 was built
    without -DSECURITY=ON (no PKI-DH / AES-GCM-GMAC / Permissions plugins)."""
    env = domains.set(domains.next_id())
    enclave = tmp_path / 'keystore' / 'enclaves' / 'probe'
    enclave.mkdir(parents=True)
    for name in ('identity_ca.cert.pem', 'cert.pem', 'key.pem', 'permissions_ca.cert.pem',
                 'governance.p7s', 'permissions.p7s'):
        (enclave / name).write_text('placeholder\n')
    env = dict(env, ROS_SECURITY_ENABLE='true', ROS_SECURITY_STRATEGY='Enforce',
               ROS_SECURITY_KEYSTORE=str(tmp_path / 'keystore'), ROS_SECURITY_ENCLAVE_OVERRIDE='/probe')
    code = ('import rclpy\nrclpy.init()\n'
            'try:\n    rclpy.create_node("probe")\nexcept Exception as e:\n    print("REFUSED", e)\n'
            'else:\n    print("CREATED")\n')
    r = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True, text=True, timeout=60)
    assert 'Found security directory' in r.stderr, r.stderr
    assert "REFUSED error creating node: This Fast DDS version doesn't have the security libraries" in r.stdout, \
        r.stdout + r.stderr
