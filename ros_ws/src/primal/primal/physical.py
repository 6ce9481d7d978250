"""Physical robots on the fleet's grid, ROS-free: snapping a metric pose to a cell, tracking one grid move.

``primal_sim agv_bridge`` runs these for one robot; tests drive them directly.

A pose (map frame, metres) snaps to the cell it lies in only when it is
finite, inside the map, on a free cell and within ``tolerance`` (a fraction
of the cell size, per axis) of that cell's centre.  Anything else is a clear
status, never a guess: ``lost`` (NaN/inf, outside the map, on an obstacle),
``off_grid`` (between cells, e.g. while driving), ``stale`` (no pose for a
while).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .grid import DELTAS, STAY, Cell

SNAP_OK, SNAP_OFF_GRID, SNAP_LOST, SNAP_STALE = "ok", "off_grid", "lost", "stale"


@dataclass(frozen=True)
class Snap:
    status: str  # one of the SNAP_ constants
    cell: Cell | None  # the cell, when status is ok (the nearest cell when off_grid)
    reason: str = ""


def cell_centre(cell: Cell, resolution: float, origin=(0.0, 0.0)) -> tuple[float, float]:
    """The map-frame centre of a cell (an unrotated map: the origin's yaw is not applied)."""
    return (origin[0] + (cell[0] + 0.5) * resolution, origin[1] + (cell[1] + 0.5) * resolution)


def snap_pose(
    x: float, y: float, grid: np.ndarray, resolution: float, origin=(0.0, 0.0), tolerance: float = 0.25
) -> Snap:
    """The cell a map-frame pose is on, or why it is on none (see the module docstring)."""
    if not (math.isfinite(x) and math.isfinite(y)):
        return Snap(SNAP_LOST, None, f"pose is not finite ({x}, {y})")
    fx, fy = (x - origin[0]) / resolution, (y - origin[1]) / resolution
    h, w = grid.shape
    cx, cy = math.floor(fx), math.floor(fy)
    if not (0 <= cx < w and 0 <= cy < h):
        return Snap(SNAP_LOST, None, f"pose ({x:.3f}, {y:.3f}) is outside the {w}x{h} map")
    if grid[cy, cx]:
        return Snap(SNAP_LOST, None, f"pose ({x:.3f}, {y:.3f}) is on obstacle cell ({cx}, {cy})")
    dx, dy = abs(fx - cx - 0.5), abs(fy - cy - 0.5)
    if max(dx, dy) > tolerance:
        return Snap(
            SNAP_OFF_GRID,
            (cx, cy),
            f"pose ({x:.3f}, {y:.3f}) is {max(dx, dy):.2f} cells from ({cx}, {cy})'s centre (tolerance {tolerance})",
        )
    return Snap(SNAP_OK, (cx, cy))


class MoveTracker:
    """One physical robot's grid moves: the last confirmed cell, the move under way and its deadline.

    ``command(step, action, now)`` starts a move from the confirmed cell;
    ``update(snap, now)`` confirms it when the pose snaps onto the target
    cell, and declares it stalled when ``timeout_s`` passes first: the robot
    then stays at its last confirmed cell (never moved on the grid) and takes
    no more moves: a robot that is blocked or broken needs a person.  One whose
    pose went silent during the move and comes back on that cell or the target
    (its computer restarted) is ready again, on the cell it came back on.
    """

    IDLE, MOVING, STALLED = "idle", "moving", "stalled"

    def __init__(self, timeout_s: float):
        self.timeout_s = float(timeout_s)
        self.confirmed: Cell | None = None
        self.target: Cell | None = None
        self.step = 0  # fleet step of the last command that ended (arrived or stalled)
        self.command_step = 0  # fleet step of the move under way
        self.deadline = math.inf
        self.state = self.IDLE
        self.silent = False  # the pose went stale during the move under way or its stall
        self._stalled_target: Cell | None = None

    def command(self, step: int, action: int, now: float) -> Cell | None:
        """Start the move for fleet ``step``; returns the target cell (None: nothing to do)."""
        if self.confirmed is None or action == STAY or self.state == self.STALLED:
            return None
        dx, dy = DELTAS[action]
        self.target = (self.confirmed[0] + int(dx), self.confirmed[1] + int(dy))
        self.command_step = int(step)
        self.deadline = now + self.timeout_s
        self.state = self.MOVING
        self.silent = False
        return self.target

    def update(self, snap: Snap, now: float) -> str:
        """Feed a pose (or its absence); returns the state."""
        if self.state in (self.MOVING, self.STALLED) and snap.status == SNAP_STALE:
            self.silent = True
        if self.state == self.MOVING:
            if snap.status == SNAP_OK and snap.cell == self.target:
                self.confirmed, self.target = snap.cell, None
                self.step, self.state = self.command_step, self.IDLE
            elif now > self.deadline:
                self._stalled_target = self.target
                self.target, self.step, self.state = None, self.command_step, self.STALLED
        elif self.state == self.STALLED:
            if self.silent and snap.status == SNAP_OK and snap.cell in (self.confirmed, self._stalled_target):
                self.confirmed, self.state, self.silent = snap.cell, self.IDLE, False
        elif snap.status == SNAP_OK and self.confirmed is None:
            self.confirmed = snap.cell
        return self.state
