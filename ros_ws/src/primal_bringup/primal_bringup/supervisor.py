"""fleet_bringup's supervision of its children: a child that exits is restarted, and every death recorded.

A child that exits is restarted after ``RespawnPolicy.delay_s`` with the command it was started with (or the
one ``restart_command`` gives, for children that must resume); one that needed ``max_restarts`` restarts
within the last ``window_s`` already is given up on.  ROS-free: the bring-up decides what a death means for
the scene; :class:`EventLogTail` says at which step of the sim it happened.
"""

from __future__ import annotations

import json
import os
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass, field


@dataclass(frozen=True)
class RespawnPolicy:
    delay_s: float = 1.0
    max_restarts: int = 3
    window_s: float = 60.0


class EventLogTail:
    """What the sim's event log says so far, read as it grows (complete lines only: a killed sim may leave
    half a line): whether the run started, its last step, and each robot's last cell."""

    def __init__(self, path: str):
        self.path = path
        self.started = False
        self.step: int | None = None
        self.cells: dict[str, tuple[int, int]] = {}
        self._offset = 0
        self._rest = b""

    def poll(self) -> None:
        try:
            with open(self.path, "rb") as f:
                if os.fstat(f.fileno()).st_size < self._offset:  # a sim started afresh rewrote it
                    self.__init__(self.path)
                f.seek(self._offset)
                data = f.read()
        except FileNotFoundError:
            return
        self._offset += len(data)
        *lines, self._rest = (self._rest + data).split(b"\n")
        for line in lines:
            e = json.loads(line)
            if e["event"] == "start":
                self.started, self.step = True, int(e["step"])
            elif e["event"] == "step":
                self.step = int(e["step"])
                self.cells.update((r["robot_id"], (r["to"]["x"], r["to"]["y"])) for r in e["robots"])
            elif "robot_id" in e and "cell" in e:  # added, held or released there
                self.cells[e["robot_id"]] = (e["cell"]["x"], e["cell"]["y"])


@dataclass
class _Child:
    cmd: list[str]
    proc: subprocess.Popen
    restarts: list[float] = field(default_factory=list)  # monotonic times
    down: dict | None = None  # the record of its death, until it is restarted
    restart_at: float | None = None
    given_up: bool = False
    finishes: bool = False


class Supervisor:
    """Starts children with ``spawn(cmd)``, notices their exits, restarts them when due.

    ``records`` holds one entry per death: process, exit status, the sim's step then (None before its first
    state), seconds since the supervisor started, seconds down (to its restart, or to :meth:`close`) and
    whether it was restarted; ``given_up`` the children it stopped restarting.
    """

    def __init__(
        self,
        policy: RespawnPolicy | None,
        spawn: Callable[[list[str]], subprocess.Popen],
        tail: EventLogTail,
        log: Callable[[str], None],
        restart_command: Callable[[str, list[str]], list[str]] = lambda name, cmd: cmd,
        notify: Callable[[str, dict], None] = lambda event, record: None,
    ):
        """``notify(event, record)`` hears each "exited", "restarted" and "given_up" as it happens (the
        record as :attr:`records` keeps it)."""
        self.policy = policy
        self._notify = notify
        self._spawn = spawn
        self._tail = tail
        self._log = log
        self._restart_command = restart_command
        self._t0 = time.monotonic()
        self._children: dict[str, _Child] = {}
        self.records: list[dict] = []
        self.given_up: list[str] = []

    def start(self, name: str, cmd: list[str], finishes: bool = False) -> subprocess.Popen:
        """Start a child; one that ``finishes`` ends its job with status 0 (no death, nothing recorded)."""
        self._children[name] = _Child(cmd, self._spawn(cmd), finishes=finishes)
        return self._children[name].proc

    def procs(self) -> dict[str, subprocess.Popen]:
        """Every child's latest process (to stop them all)."""
        return {name: c.proc for name, c in self._children.items()}

    def poll(self) -> list[dict]:
        """Restart the children that are due; the records of those that exited since the last call."""
        now = time.monotonic()
        exited = []
        for name, c in self._children.items():
            if c.restart_at is not None and now >= c.restart_at:
                c.proc = self._spawn(self._restart_command(name, c.cmd))
                c.restarts.append(now)
                c.down.update(downtime_s=round(now - self._t0 - c.down["at_s"], 3), restarted=True)
                self._log(f"restarted {name} ({c.down['downtime_s']:g} s down)")
                self._notify("restarted", c.down)
                c.restart_at = c.down = None
            elif c.down is None and not c.given_up and c.proc.poll() is not None:
                self._tail.poll()
                c.down = {
                    "process": name,
                    "status": c.proc.returncode,
                    "step": self._tail.step,
                    "at_s": round(now - self._t0, 3),
                    "downtime_s": None,
                    "restarted": False,
                }
                if not (c.finishes and c.proc.returncode == 0):
                    self.records.append(c.down)
                    self._notify("exited", c.down)
                exited.append(c.down)
        return exited

    def restart(self, name: str) -> int:
        """Schedule a restart of a child that exited: which restart within the window it is (1 to
        ``max_restarts``), or 0 when it used them up or there is no policy (it is given up on)."""
        c = self._children[name]
        now = time.monotonic()
        recent = sum(now - t < self.policy.window_s for t in c.restarts) if self.policy else 0
        if self.policy is None or recent >= self.policy.max_restarts:
            c.given_up = True
            self.given_up.append(name)
            if c.down is not None:
                self._notify("given_up", c.down)
            return 0
        c.restart_at = now + self.policy.delay_s
        return recent + 1

    def close(self) -> dict:
        """The records, the children still down counted down to now: ``{"deaths": [...], "given_up": [...]}``."""
        now = time.monotonic() - self._t0
        for r in self.records:
            if r["downtime_s"] is None:
                r["downtime_s"] = round(now - r["at_s"], 3)
        return {"deaths": self.records, "given_up": self.given_up}
