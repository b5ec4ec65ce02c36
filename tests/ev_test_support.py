"""Helpers shared by the top-level test files (conftest.py puts this folder on sys.path: the
test files are imported with --import-mode=importlib)."""
import csv
import os
import time

import pytest


def wait_for(pred, timeout_s, what, proc=None, poll_s=0.05):
    """Poll ``pred`` until it returns something true (returned); fail after ``timeout_s``, or at
    once if ``proc`` (an `ev run` Popen) has ended before that."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        got = pred()
        if got:
            return got
        if proc is not None and proc.poll() is not None:
            pytest.fail(f'ev run ended ({proc.returncode}) before {what}: {proc.stderr.read()[-2000:]}')
        time.sleep(poll_s)
    pytest.fail(f'timed out after {timeout_s} s waiting for {what}')


def child_pid(parent: int, node: str) -> int:
    """The pid of the child of ``parent`` running ``node`` (its --ros-args remap names it)."""
    for d in os.listdir('/proc'):
        if not d.isdigit():
            continue
        try:
            with open(f'/proc/{d}/stat') as f:
                ppid = int(f.read().rsplit(')', 1)[1].split()[1])
            with open(f'/proc/{d}/cmdline', 'rb') as f:
                cmd = f.read().split(b'\0')
        except (OSError, ValueError, IndexError):
            continue
        if ppid == parent and f'__node:={node}'.encode() in cmd:
            return int(d)
    raise LookupError(f'no child {node} of {parent}')


def csv_rows(path):
    try:
        with open(path, newline='') as f:
            rows = list(csv.reader(f))
    except OSError:
        return None, []
    if not rows:
        return None, []
    return rows[0], [r for r in rows[1:] if len(r) == len(rows[0])]


def sim_time_in_csv(path) -> float:
    _, rows = csv_rows(path)
    return float(rows[-1][0]) if rows else -1.0


def kill_if_running(*procs):
    """For a test's finally: SIGKILL and reap every Popen still running (one that failed the test)."""
    for p in procs:
        if p.poll() is None:
            p.kill()
            p.wait()
