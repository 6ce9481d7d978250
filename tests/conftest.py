"""Fixtures for tests that start ROS 2 nodes.

Every test runs in its own ROS domain on localhost discovery, so tests, and CI
runs side by side on one machine, never see each other's nodes:

- ``ros_domain_id`` (automatic): a domain id in 1..101 that no other test of
  this session used and no concurrent run holds (a lock file per id), set as
  ``ROS_DOMAIN_ID`` with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``.
  Started nodes get the fleet's Fast DDS profile, as ``scripts/env.sh``
  sets it, unless the caller set one.
- ``ros_context``: rclpy initialised for this test only, on that domain.
- ``ros_node``: a node in that context; ``ros_executor``: an executor for it.
- ``ros_processes``: starts real processes (``.start(args)``, ``.python(script)``)
  that inherit the environment, logs them under the test's tmp_path, and
  stops them all afterwards (SIGINT, then SIGKILL, then ``fastdds shm clean``).

Wait for discovery with ``ros_helpers.wait_for_publishers`` /
``wait_for_subscribers`` / ``wait_until``, never with a sleep.
"""

from __future__ import annotations

import fcntl
import os
import re
import tempfile
from pathlib import Path

import pytest

from ros_helpers import RosProcesses, require_ros_env

DDS_PROFILE = Path(__file__).resolve().parents[1] / "ros_ws/src/primal_sim/config/fastdds.xml"

DOMAIN_IDS = range(1, 102)
_LOCK_DIR = Path(tempfile.gettempdir()) / "primal-fleet-ros-domains"
_used_this_session: set[int] = set()


# A test that uses one of these starts rclpy or ROS processes: it is marked ``ros``.
ROS_FIXTURES = {"ros_context", "ros_node", "ros_executor", "ros_processes"}


def pytest_collection_modifyitems(items):
    for item in items:
        if ROS_FIXTURES.intersection(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.ros)


def _acquire_domain_id():
    """An unheld domain id, preferring ids this session has not used; and its held lock."""
    try:
        _LOCK_DIR.mkdir(mode=0o1777, exist_ok=True)
    except OSError:
        pass
    n = len(DOMAIN_IDS)
    # Start where the pid points, so concurrent sessions rarely probe the same ids.
    start = (os.getpid() + len(_used_this_session)) % n
    candidates = [DOMAIN_IDS[(start + i) % n] for i in range(n)]
    candidates.sort(key=lambda d: d in _used_this_session)
    for domain_id in candidates:
        try:
            lock = open(_LOCK_DIR / f"{domain_id}.lock", "a")
        except OSError:
            continue
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            lock.close()
            continue
        _used_this_session.add(domain_id)
        return domain_id, lock
    raise RuntimeError(f"every ROS domain id in {DOMAIN_IDS} is held by another test run")


@pytest.fixture(autouse=True)
def ros_domain_id(monkeypatch) -> int:
    domain_id, lock = _acquire_domain_id()
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    # Deprecated in Jazzy and would conflict with the range above.
    monkeypatch.delenv("ROS_LOCALHOST_ONLY", raising=False)
    monkeypatch.delenv("ROS_STATIC_PEERS", raising=False)
    if not os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE"):
        monkeypatch.setenv("FASTRTPS_DEFAULT_PROFILES_FILE", str(DDS_PROFILE))
    try:
        yield domain_id
    finally:
        lock.close()


@pytest.fixture
def ros_context(ros_domain_id):
    """rclpy initialised for this test alone; shut down afterwards."""
    require_ros_env()
    import rclpy
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    context = Context()
    # No rclpy signal handlers: Ctrl-C must stop pytest, not one test's context.
    rclpy.init(context=context, domain_id=ros_domain_id, signal_handler_options=SignalHandlerOptions.NO)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


@pytest.fixture
def ros_node(ros_context, request):
    import rclpy

    name = "test_" + re.sub(r"\W", "_", request.node.name)[:50]
    node = rclpy.create_node(name, context=ros_context)
    try:
        yield node
    finally:
        node.destroy_node()


@pytest.fixture
def ros_executor(ros_context, ros_node):
    from rclpy.executors import SingleThreadedExecutor

    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(ros_node)
    try:
        yield executor
    finally:
        executor.shutdown(timeout_sec=1.0)


@pytest.fixture
def ros_processes(ros_domain_id, tmp_path):
    """Starts processes for the test; every one is stopped at teardown."""
    log_dir = tmp_path / "ros_logs"
    log_dir.mkdir()
    env = dict(os.environ)
    # rclpy logs to files under ROS_LOG_DIR; keep them with the test's output.
    env.setdefault("ROS_LOG_DIR", str(log_dir / "ros"))
    procs = RosProcesses(log_dir, env)
    try:
        yield procs
    finally:
        procs.stop_all()


@pytest.fixture(scope="session")
def local_ray():
    """One local Ray runtime (2 CPUs) for the tests that spread work over Ray workers: started on first use,
    shut down when the session ends (starting one costs seconds)."""
    import ray

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        yield ray
    finally:
        ray.shutdown()
