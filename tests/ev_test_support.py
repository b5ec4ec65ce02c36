"""Helpers shared by the top-level test files (conftest.py puts this folder on sys.path: the
test files are imported with --import-mode=importlib)."""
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
