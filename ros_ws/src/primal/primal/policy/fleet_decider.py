"""Deciding fleet moves with the policy, ROS-free: fleet state of step k in, moves for step k + 1 out.

Both planner nodes (one robot per process, or many robots batched in one
process) run this same class, so they decide identically: each robot's
observation is built from the map and every robot's cell and goal (others
are seen only through the field of view), and :meth:`PolicyRunner.decide`
keeps each robot's LSTM state by id and draws sampled actions per
(robot, step).  :class:`DistanceDecider` stands in for the policy where no
model should matter (shortest-path asks, which the sim's shield resolves as
PIBT).
"""

from __future__ import annotations

from collections.abc import Collection, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..fleet import RESCUE, RobotView
from ..grid import DELTAS, NUM_ACTIONS, STAY, Cell
from ..observation import ObservationBuilder
from ..planners.astar import INF, distance_cache
from ..world import valid_action_masks

if TYPE_CHECKING:  # torch stays out of processes that only use the message types (the sim node)
    from .rollout import PolicyRunner


@dataclass(frozen=True)
class Decision:
    robot_id: str
    step: int  # the fleet step the move is for
    action: int
    probabilities: np.ndarray  # float32 (5,)


def read_entries(grid: np.ndarray, robots: Sequence[RobotView], warnings: list[str]):
    """The robots of a fleet state a decider can use: ``(ids, cells, goals)``, each robot once, cell and goal
    on the map; one line in ``warnings`` for each entry left out."""
    h, w = grid.shape
    ids: list[str] = []
    cells: list[Cell] = []
    goals: list[Cell] = []
    seen: set[str] = set()
    for r in robots:
        if r.robot_id in seen:
            warnings.append(f"robot {r.robot_id!r}: listed twice in the fleet state; the second entry left out")
            continue
        (cx, cy), (gx, gy) = r.cell, r.goal
        if not (0 <= cx < w and 0 <= cy < h and 0 <= gx < w and 0 <= gy < h):
            bad = [
                f"{name} {c} is outside the {w}x{h} map"
                for name, c in (("cell", r.cell), ("goal", r.goal))
                if not (0 <= c[0] < w and 0 <= c[1] < h)
            ]
            warnings.append(f"robot {r.robot_id!r}: {'; '.join(bad)}; left out")
            continue
        seen.add(r.robot_id)
        ids.append(r.robot_id)
        cells.append(r.cell)
        goals.append(r.goal)
    return ids, cells, goals


class _OnOneMap:
    """What every decider does with the map: keep it, and start over when another one comes."""

    grid: np.ndarray | None = None

    @property
    def has_map(self) -> bool:
        return self.grid is not None

    def set_map(self, grid: np.ndarray) -> bool:
        """Use ``grid`` from now on; returns False when it is the map already in use."""
        grid = np.asarray(grid, dtype=bool)
        if self.grid is not None and self.grid.shape == grid.shape and np.array_equal(self.grid, grid):
            return False
        self.grid = grid
        self._map_changed(grid)
        return True

    def _map_changed(self, grid: np.ndarray) -> None:
        pass


class FleetDecider(_OnOneMap):
    """The policy deciding for a set of robots, one fleet step at a time.

    A robot's LSTM state is reset when its goal changes, when it leaves the
    fleet state (it starts afresh if it comes back) and when the step count
    goes backwards (a restarted sim).  A step is decided at most once.
    """

    def __init__(self, runner: PolicyRunner, distance_cap: float | None = None, step_resolution: str = "random_order"):
        self.runner = runner
        # Under the shield a robot may ask for an occupied cell (it follows, or its holder makes room), as
        # ``primal solve --planner primal+shield`` decides: the "valid" filter then only applies in random_order.
        self.filter_moves = runner.rule.action_filter == "valid" and step_resolution != "shield"
        self.distance_cap = runner.distance_cap if distance_cap is None else distance_cap
        self.builder: ObservationBuilder | None = None
        self.last_step: int | None = None
        self._goals: dict[str, Cell] = {}  # robots with LSTM state, and the goal it was built for
        self._last_cell: dict[
            str, Cell
        ] = {}  # each robot's cell in the previous state (the action filter's "previous")

    def _map_changed(self, grid: np.ndarray) -> None:
        self.builder = ObservationBuilder(
            grid,
            fov=self.runner.net.config.fov,
            distance_cap=self.distance_cap,
            path_channel=self.runner.net.config.path_channel,
        )
        # Memories of another map mean nothing on this one.
        self.runner.reset(list(self._goals))
        self._goals.clear()
        self._last_cell.clear()

    def decide(
        self, step: int, robots: Sequence[RobotView], controlled: Collection[str] | None = None
    ) -> tuple[list[Decision], list[str]]:
        """Moves for step ``step + 1`` of the ``controlled`` robots (all by default) present in the state
        of ``step``; and one warning line per robot entry left out as malformed.

        Returns no decisions for a step already decided.
        """
        if self.builder is None or self.grid is None:
            raise RuntimeError("FleetDecider.decide before set_map")
        warnings: list[str] = []
        if self.last_step is not None:
            if step == self.last_step:
                return [], warnings
            if step < self.last_step:
                warnings.append(f"fleet step went back from {self.last_step} to {step}: a new episode, memories reset")
                self.runner.reset(list(self._goals))
                self._goals.clear()
                self._last_cell.clear()
        self.last_step = step

        ids, cells, goals = read_entries(self.grid, robots, warnings)

        wanted = None if controlled is None else set(controlled)  # a list's `in` made this 12 ms at 1024 robots
        mine = [i for i, rid in enumerate(ids) if wanted is None or rid in wanted]
        keys = [ids[i] for i in mine]
        present = set(keys)
        gone = [rid for rid in self._goals if rid not in present]
        changed = [rid for i, rid in zip(mine, keys) if rid in self._goals and self._goals[rid] != goals[i]]
        self.runner.reset(gone + changed)
        for rid in gone:
            del self._goals[rid]
        if not keys:
            return [], warnings
        for i, rid in zip(mine, keys):
            self._goals[rid] = goals[i]
        positions = np.array(cells).reshape(-1, 2)
        maps, vectors = self.builder.build(positions, np.array(goals).reshape(-1, 2), agents=mine)
        valid = None
        if self.filter_moves:
            previous = np.array([self._last_cell.get(rid, c) for rid, c in zip(ids, cells)]).reshape(-1, 2)
            valid = valid_action_masks(self.grid, positions, previous, agents=mine)
        self._last_cell = dict(zip(ids, cells))
        actions, probs = self.runner.decide(keys, maps, vectors, step=step, valid=valid)
        return [Decision(rid, step + 1, a, p) for rid, a, p in zip(keys, actions.tolist(), probs)], warnings


class DistanceDecider(_OnOneMap):
    """The stand-in for the policy that needs no model: each robot asks for its move along a shortest path to
    its goal (of equals, one into a cell no robot stands on, then the lowest action id; STAY on the goal) and
    states no preference among the others (uniform probabilities).

    The sim's shield ranks the cells of a robot without a confident preference as PIBT does (closer, stay,
    farther, by true distance), so under ``step_resolution: shield`` the fleet steps as plain PIBT: the same
    moves from the same states, whatever model is shipped.  Under ``random_order`` the asks execute as sent,
    and two robots that face each other in a corridor wait for ever.
    """

    PROBABILITIES = np.full(NUM_ACTIONS, 1.0 / NUM_ACTIONS, dtype=np.float32)

    def __init__(self) -> None:
        self.last_step: int | None = None

    def decide(
        self, step: int, robots: Sequence[RobotView], controlled: Collection[str] | None = None
    ) -> tuple[list[Decision], list[str]]:
        """As :meth:`FleetDecider.decide`."""
        if self.grid is None:
            raise RuntimeError("DistanceDecider.decide before set_map")
        warnings: list[str] = []
        if step == self.last_step:
            return [], warnings
        self.last_step = step
        ids, cells, goals = read_entries(self.grid, robots, warnings)
        wanted = None if controlled is None else set(controlled)
        mine = [i for i, rid in enumerate(ids) if wanted is None or rid in wanted]
        if not mine:
            return [], warnings
        h, w = self.grid.shape
        tables = distance_cache(self.grid).tables
        pos = np.array([cells[i] for i in mine], dtype=np.int64).reshape(-1, 2)
        goal = np.array([goals[i] for i in mine], dtype=np.int64).reshape(-1, 2)
        targets = pos[:, None, :] + DELTAS[None, :, :]  # (k, 5, 2): each action's cell, STAY's the robot's own
        x, y = targets[..., 0], targets[..., 1]
        inside = (x >= 0) & (x < w) & (y >= 0) & (y < h)
        v = np.where(inside, y * w + x, 0)
        d = tables.values((goal[:, 1] * w + goal[:, 0]).tolist(), tables.slot[v])
        d[~inside | self.grid.ravel()[v]] = INF
        # Of equally short moves, one into a cell no robot stands on: a physical robot makes only the move it
        # asked for, so it must not wait behind a robot parked on its goal when a way round is as short.
        flat = np.array(cells, dtype=np.int64).reshape(-1, 2)
        taken = np.isin(v, flat[:, 1] * w + flat[:, 0])
        taken[:, STAY] = False
        actions = (2 * d + taken).argmin(axis=1).tolist()  # the first of equals; STAY where no move gets closer
        return [Decision(ids[i], step + 1, a, self.PROBABILITIES.copy()) for i, a in zip(mine, actions)], warnings


class SharedDecider:
    """One :class:`FleetDecider` for several planners of one process (a planner container's nodes), each
    deciding for robots of its own: the first of them to take a fleet state decides for every member's
    robots in one network call, and each takes its own robots' decisions from that.

    A robot's decision is the one a decider of its own would make (the same observation, LSTM state by
    robot id and per-(robot, step) draws), as a fleet planner's already is; robots the rescue commands
    are left out, as every planner leaves them out.
    """

    def __init__(self, decider: FleetDecider | DistanceDecider):
        self.decider = decider
        self.members: set[str] = set()
        # The last two steps' decisions by robot: a member that takes state k after another took k + 1
        # (it was not ready in the executor's pass) gets k's, not a re-decision that would read as a new episode.
        self._decided: dict[int, dict[str, Decision]] = {}

    @property
    def has_map(self) -> bool:
        return self.decider.has_map

    def set_map(self, grid: np.ndarray) -> bool:
        return self.decider.set_map(grid)

    def decide(
        self, step: int, robots: Sequence[RobotView], controlled: Collection[str]
    ) -> tuple[list[Decision], list[str]]:
        """:meth:`FleetDecider.decide` for ``controlled`` (a member's robots); the warnings go to the
        member that decided the step for all."""
        warnings: list[str] = []
        if step not in self._decided:
            members = [r.robot_id for r in robots if r.robot_id in self.members and r.planner != RESCUE]
            decisions, warnings = self.decider.decide(step, robots, members)
            self._decided = {k: v for k, v in self._decided.items() if k == step - 1}
            self._decided[step] = {d.robot_id: d for d in decisions}
        decided = self._decided[step]
        return [decided[rid] for rid in controlled if rid in decided], warnings


def run_fleet(
    decider: FleetDecider | DistanceDecider, sim, max_steps: int, stop_when_solved: bool = True, source: str = "primal"
) -> dict:
    """The ROS scene without ROS: ``decider`` plans every robot of ``sim`` (a started or fresh
    :class:`primal.fleet.FleetSim`) step by step, as the sim node and planner nodes do when every
    move arrives in time (sent by ``source``, the nodes' ``planner``); returns the summary.  Tests compare
    the nodes' event logs with this run."""
    decider.set_map(sim.grid)
    sim.start()
    while sim.step < max_steps and not (stop_when_solved and sim.solved()):
        views = [RobotView(r.robot_id, r.cell, r.goal) for r in sim.state()]
        decisions, _ = decider.decide(sim.step, views)
        for d in decisions:
            sim.submit_move(d.robot_id, d.step, d.action, source=source, probabilities=d.probabilities)
        sim.advance()
    return sim.summary()
