"""Helpers for tests that talk to real ROS 2 processes.

The fixtures that use them live in ``tests/conftest.py``. rclpy is imported
inside the functions, so the ROS-free tests run without the ROS environment.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

# Discovery takes up to about 3 s on this kind of machine; leave room for a
# loaded CI box.
DISCOVERY_TIMEOUT_S = 15.0
# SIGINT lets rclpy shut down and release its shared memory; past this, SIGKILL.
STOP_GRACE_S = 5.0


def require_ros_env() -> None:
    """Fail with the fix when the test runs outside ``scripts/env.sh``."""
    try:
        import primal_msgs.msg  # noqa: F401
    except ImportError as e:
        import pytest

        pytest.fail(
            f"primal_msgs is not importable ({e}): run the tests with `make test`, or `source scripts/env.sh` first",
            pytrace=False,
        )


class RosProcess:
    """One started process: its Popen, its log files, its process group."""

    def __init__(self, name: str, popen: subprocess.Popen, stdout: Path, stderr: Path):
        self.name = name
        self.popen = popen
        self.stdout_path = stdout
        self.stderr_path = stderr

    @property
    def pid(self) -> int:
        return self.popen.pid

    @property
    def returncode(self) -> int | None:
        return self.popen.poll()

    def stdout(self) -> str:
        return self.stdout_path.read_text(errors="replace")

    def stderr(self) -> str:
        return self.stderr_path.read_text(errors="replace")

    def describe(self, tail_lines: int = 30) -> str:
        """Exit status and the end of both logs, for a failure message."""

        def tail(text: str) -> str:
            return "\n".join(text.splitlines()[-tail_lines:]) or "(empty)"

        return (
            f"process {self.name!r} (pid {self.pid}, exit {self.returncode})\n"
            f"--- stdout ({self.stdout_path}) ---\n{tail(self.stdout())}\n"
            f"--- stderr ({self.stderr_path}) ---\n{tail(self.stderr())}"
        )

    def assert_running(self) -> None:
        if self.popen.poll() is not None:
            raise AssertionError(f"exited early: {self.describe()}")

    def _group_alive(self) -> bool:
        try:
            os.killpg(self.pid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            return True
        return True


class RosProcesses:
    """Starts processes for one test and stops every one of them afterwards."""

    def __init__(self, log_dir: Path, env: dict[str, str]):
        self.log_dir = log_dir
        self.env = env
        self.processes: list[RosProcess] = []
        self.killed: list[str] = []

    def start(
        self,
        args: Sequence[str],
        name: str | None = None,
        env: dict[str, str] | None = None,
        cwd: str | os.PathLike | None = None,
    ) -> RosProcess:
        """Start ``args`` in its own process group, logs under the test's tmp_path."""
        name = name or Path(str(args[0 if args[0] != sys.executable else 1])).stem
        index = len(self.processes)
        stdout = self.log_dir / f"{index:02d}-{name}.stdout.log"
        stderr = self.log_dir / f"{index:02d}-{name}.stderr.log"
        full_env = dict(self.env)
        full_env["PYTHONUNBUFFERED"] = "1"
        if env:
            full_env.update(env)
        with open(stdout, "wb") as out, open(stderr, "wb") as err:
            popen = subprocess.Popen(
                list(map(str, args)),
                stdin=subprocess.DEVNULL,
                stdout=out,
                stderr=err,
                env=full_env,
                cwd=cwd,
                start_new_session=True,
            )
        proc = RosProcess(name, popen, stdout, stderr)
        self.processes.append(proc)
        return proc

    def python(self, script: str | os.PathLike, *args: str, **kwargs) -> RosProcess:
        """Start a Python script with this interpreter (the venv's)."""
        kwargs.setdefault("name", Path(script).stem)
        return self.start([sys.executable, str(script), *args], **kwargs)

    def stop(self, *procs: RosProcess, grace_s: float = STOP_GRACE_S) -> None:
        """SIGINT each group, wait, SIGKILL what is left; returns when all are gone."""
        procs = procs or tuple(self.processes)
        for p in procs:
            if p.popen.poll() is None:
                _signal_group(p, signal.SIGINT)
        deadline = time.monotonic() + grace_s
        for p in procs:
            try:
                p.popen.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
        for p in procs:
            # A leader that exited can leave children behind in its group.
            if p.popen.poll() is None or p._group_alive():
                _signal_group(p, signal.SIGKILL)
                self.killed.append(p.name)
                p.popen.wait()

    def stop_all(self) -> None:
        self.stop()
        if self.killed:
            clean_fastdds_shm()


def _signal_group(p: RosProcess, sig: int) -> None:
    try:
        os.killpg(p.pid, sig)
    except ProcessLookupError:
        pass


def robot_states(msg) -> list:
    """A FleetState's robots, one primal_msgs/RobotState each (the message carries flat arrays)."""
    from primal_ros.interface import robot_states as states

    return states(msg)


def clean_fastdds_shm() -> None:
    """Remove the shared-memory segments a killed Fast DDS participant leaves in /dev/shm."""
    # The venv's (pip set-up) or the one on PATH (/opt/ros/jazzy/bin on a ROS install).
    fastdds = Path(sys.executable).parent / "fastdds"
    fastdds = str(fastdds) if fastdds.exists() else shutil.which("fastdds")
    if fastdds:
        subprocess.run([fastdds, "shm", "clean"], capture_output=True, timeout=30, check=False)


EXIT_GRACE_S = 1.0  # how long wait_until still takes messages from a process that has just exited


def wait_until(
    predicate: Callable[[], bool],
    what: str,
    timeout: float = DISCOVERY_TIMEOUT_S,
    executor=None,
    processes: Iterable[RosProcess] = (),
) -> None:
    """Poll ``predicate`` until true, spinning ``executor`` meanwhile if given.

    Fails with ``what`` when the deadline passes, or, with its logs, when one
    of ``processes`` has exited and what it sent last (``EXIT_GRACE_S``) does
    not make ``predicate`` true.
    """
    processes = list(processes)
    deadline = time.monotonic() + timeout
    while not predicate():
        exited = [p for p in processes if p.popen.poll() is not None]
        if exited:
            # What it published before it exited may still be on its way (a sim that ends its episode
            # right after its last state): a last look before failing.
            grace = time.monotonic() + EXIT_GRACE_S
            while executor is not None and time.monotonic() < grace:
                executor.spin_once(timeout_sec=0.02)
                if predicate():
                    return
            exited[0].assert_running()
        if time.monotonic() > deadline:
            logs = "\n".join(p.describe() for p in processes)
            raise AssertionError(f"timed out after {timeout:.1f} s waiting for {what}\n{logs}")
        if executor is not None:
            executor.spin_once(timeout_sec=0.02)
        else:
            time.sleep(0.02)


def wait_for_publishers(subscription, count: int = 1, **kwargs) -> None:
    """Wait until ``subscription`` is matched with at least ``count`` publishers."""
    wait_until(
        lambda: subscription.get_publisher_count() >= count,
        f"{count} publisher(s) on {subscription.topic_name}",
        **kwargs,
    )


def wait_for_subscribers(publisher, count: int = 1, **kwargs) -> None:
    """Wait until ``publisher`` is matched with at least ``count`` subscriptions."""
    wait_until(
        lambda: publisher.get_subscription_count() >= count,
        f"{count} subscriber(s) on {publisher.topic_name}",
        **kwargs,
    )


def wait_for_service(client, **kwargs) -> None:
    """Wait until ``client``'s service has a server."""
    wait_until(client.service_is_ready, f"service {client.srv_name}", **kwargs)


def call_service(node, executor, srv_type, name: str, processes: Iterable[RosProcess] = (), **fields):
    """Call service ``name`` from ``node`` with a request of ``fields``; its response, once it came."""
    processes = list(processes)
    client = node.create_client(srv_type, name)
    wait_for_service(client, processes=processes)
    future = client.call_async(srv_type.Request(**fields))
    wait_until(future.done, f"{name} answer", executor=executor, processes=processes)
    return future.result()
