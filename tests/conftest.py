"""Shared fixtures of the top-level tests: DDS stays on loopback, each graph gets its own domain."""
import itertools
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))     # ev_test_support for the test files
VENV = Path(sys.executable).parent.parent
LOOPBACK = {'ROS_LOCALHOST_ONLY': '1', 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
            'AMENT_PREFIX_PATH': str(VENV)}
# before anything in this process touches rclpy
os.environ.update(LOOPBACK)

# ROS domain ids 100..229 (Fast DDS on Linux takes up to 232), handed out in turn from a start
# offset by the pid so that concurrent sessions rarely collide; after 130 they wrap around (the
# graphs of earlier tests have ended by then).
_FIRST, _COUNT = 100, 130
_DOMAINS = itertools.count((os.getpid() % 13) * 10)


def next_domain_id() -> int:
    d = _FIRST + next(_DOMAINS) % _COUNT
    assert _FIRST <= d < _FIRST + _COUNT
    return d


def set_domain(domain_id: int) -> dict:
    """Select ``domain_id`` for rclpy contexts created from now on in this process; returns an env
    for subprocesses in that domain (loopback only)."""
    os.environ.update(LOOPBACK, ROS_DOMAIN_ID=str(domain_id))
    return dict(os.environ)


@pytest.fixture
def domain_env():
    """A fresh domain for this test: the env for subprocesses (also set in os.environ)."""
    return set_domain(next_domain_id())


@pytest.fixture(scope='session')
def colcon_install(tmp_path_factory):
    """A colcon build (up to ev_motor_sim) of a clean copy of the workspace; its install/ path."""
    root = tmp_path_factory.mktemp('colcon')
    for pkg in ('ev_core', 'ev_msgs_py', 'ev_motor_sim'):   # ev_motor_sim and what it depends on
        shutil.copytree(REPO / 'ros2_ws' / 'src' / pkg, root / 'src' / pkg,
                        ignore=shutil.ignore_patterns('build', 'install', 'log', '*.egg-info', '__pycache__'))
    env = dict(os.environ, **LOOPBACK, PATH=f"{VENV / 'bin'}{os.pathsep}{os.environ.get('PATH', '')}",
               PYTHONDONTWRITEBYTECODE='1')
    r = subprocess.run([str(VENV / 'bin' / 'colcon'), '--log-base', 'log', 'build', '--base-paths', 'src',
                        '--build-base', 'build', '--install-base', 'install'],
                       cwd=root, env=env, capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return root / 'install'


class _Domains:
    next_id = staticmethod(next_domain_id)
    set = staticmethod(set_domain)
    loopback = LOOPBACK
    venv = VENV


@pytest.fixture(scope='session')
def domains():
    """next_id() -> a fresh domain id; set(id) -> selects it for this process and returns the env
    for subprocesses (the test files are imported with --import-mode=importlib: no `import conftest`)."""
    return _Domains
