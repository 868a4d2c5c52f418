"""Test-session setup: DDS on loopback only, and a ROS domain of this session's own."""
from __future__ import annotations

import contextlib
import os
import sys
import threading
from pathlib import Path

import pytest

from hdi_detector.ros_env import enforce_loopback, loopback_env

enforce_loopback()
# A distinct domain per pytest process, so parallel sessions on one machine never see each other.
_DOMAIN_LOCKS: list = []


def _claim_domain_id(skip: frozenset[int] | set[int] = frozenset()) -> int:
    """A DDS domain no other test session on this machine holds: concurrent sessions (two checkouts, a CI job
    beside a developer's run) on one domain would hear each other's /clock and topics. Held by an flock on a
    file in the temp dir until this process ends; HDI_TEST_DOMAIN_ID forces one."""
    forced = os.environ.get('HDI_TEST_DOMAIN_ID')
    if forced and not skip:
        return int(forced)
    import fcntl
    import tempfile
    start = os.getpid() % 90
    for k in range(90):
        domain = 10 + (start + k) % 90
        if domain in skip:
            continue
        lock = open(os.path.join(tempfile.gettempdir(), f'hdi_test_domain_{domain}.lock'), 'w')
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            lock.close()
            continue
        _DOMAIN_LOCKS.append(lock)
        return domain
    raise RuntimeError('no free ROS_DOMAIN_ID in 10..99 for the tests (90 test sessions running?)')


TEST_DOMAIN_ID = _claim_domain_id()


@pytest.fixture
def private_domain():
    """``(domain_id, rclpy context)`` on a domain of this test's own (flocked like TEST_DOMAIN_ID): nothing an
    earlier test of this session left on the session's domain (an undestroyed publisher in this process, a
    slow-dying node) can be matched by it. For the lock-step tests, where one stray endpoint changes what the
    barrier waits for."""
    import rclpy
    from rclpy.context import Context

    held = len(_DOMAIN_LOCKS)
    domain = _claim_domain_id(skip={TEST_DOMAIN_ID})
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    try:
        yield domain, ctx
    finally:
        ctx.try_shutdown()
        for lock in _DOMAIN_LOCKS[held:]:
            lock.close()
        del _DOMAIN_LOCKS[held:]
os.environ['ROS_DOMAIN_ID'] = str(TEST_DOMAIN_ID)


@contextlib.contextmanager
def own_domain():
    """A ROS domain of its own (flocked like TEST_DOMAIN_ID) while the block runs: for a lock-step flight flown
    beside another one (test/flight_pool.py); thread-safe."""
    with _CLAIM_LOCK:
        held = len(_DOMAIN_LOCKS)
        domain = _claim_domain_id(skip={TEST_DOMAIN_ID})
        lock = _DOMAIN_LOCKS.pop(held)
    try:
        yield domain
    finally:
        lock.close()


_CLAIM_LOCK = threading.Lock()

REPO_ROOT = Path(__file__).resolve().parents[1]
# CI and the developers' machines put shared/ beside the clone; HDI_SHARED points elsewhere.
SHARED = Path(os.environ.get('HDI_SHARED', REPO_ROOT.parent / 'shared'))
REAL_FLIGHTS = SHARED / 'real_flights'
REAL_HANDOVER = SHARED / 'real_handover'
# The real data live outside the package (their README says why): a clone without them skips, saying so.
needs_real_flights = pytest.mark.skipif(
    not REAL_FLIGHTS.is_dir(), reason=f'real QDrone flights not found at {REAL_FLIGHTS} (put shared/ beside the '
    'clone or set HDI_SHARED)')
needs_real_handover = pytest.mark.skipif(
    not REAL_HANDOVER.is_dir(), reason=f'real QDrone handover recordings not found at {REAL_HANDOVER} (put shared/ '
    'beside the clone or set HDI_SHARED)')


@pytest.fixture
def ros_env() -> dict[str, str]:
    """Environment for child processes that touch DDS (loopback, this session's domain)."""
    return loopback_env(TEST_DOMAIN_ID)


@pytest.fixture
def python_exe() -> str:
    """The interpreter running the tests (the project venv's)."""
    return sys.executable


@pytest.fixture
def rclpy_context():
    """An initialised rclpy context of the test's own, shut down afterwards."""
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx)
    try:
        yield ctx
    finally:
        ctx.try_shutdown()
