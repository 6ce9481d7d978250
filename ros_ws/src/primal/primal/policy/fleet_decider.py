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

from ..fleet import RESCUE, FleetTable, RobotView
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


@dataclass(frozen=True)
class Decisions:
    """One step's decisions for many robots, as columns (a :class:`Decision` each cost 2.5 ms a step at
    1024 robots, which a batched planner sends as one message)."""

    step: int  # the fleet step the moves are for
    robot_ids: list[str]
    actions: np.ndarray  # int64 (n,)
    probabilities: np.ndarray  # float32 (n, 5)

    @classmethod
    def none(cls, step: int) -> Decisions:
        return cls(step, [], np.zeros(0, dtype=np.int64), np.zeros((0, NUM_ACTIONS), dtype=np.float32))

    def __len__(self) -> int:
        return len(self.robot_ids)

    def rows(self, indices: Sequence[int]) -> Decisions:
        at = np.asarray(indices, dtype=np.int64)
        return Decisions(self.step, [self.robot_ids[i] for i in indices], self.actions[at], self.probabilities[at])

    def as_list(self) -> list[Decision]:
        actions = self.actions.tolist()
        return [Decision(rid, self.step, a, p) for rid, a, p in zip(self.robot_ids, actions, self.probabilities)]


def read_entries(grid: np.ndarray, robots: FleetTable, warnings: list[str]) -> tuple[list[str], np.ndarray, np.ndarray]:
    """The robots of a fleet state a decider can use: ``(ids, cells, goals)``, each robot once, cell and goal
    on the map; one line in ``warnings`` for each entry left out."""
    h, w = grid.shape
    ids, cells, goals = robots.robot_ids, robots.cells, robots.goals
    both = np.concatenate([cells, goals], axis=1).reshape(-1, 2, 2)
    on_map = np.all((both >= 0) & (both < (w, h)), axis=2)  # (n, 2): cell, goal
    if on_map.all() and len(set(ids)) == len(ids):
        return ids, cells, goals
    keep: list[int] = []
    seen: set[str] = set()
    for i, rid in enumerate(ids):
        if rid in seen:
            warnings.append(f"robot {rid!r}: listed twice in the fleet state; the second entry left out")
            continue
        if not on_map[i].all():
            bad = [
                f"{name} {tuple(both[i, k].tolist())} is outside the {w}x{h} map"
                for k, name in enumerate(("cell", "goal"))
                if not on_map[i, k]
            ]
            warnings.append(f"robot {rid!r}: {'; '.join(bad)}; left out")
            continue
        seen.add(rid)
        keep.append(i)
    return [ids[i] for i in keep], cells[keep], goals[keep]


class _Decides:
    """A decider's two forms of one call: the decisions as columns, or a :class:`Decision` each."""

    def decide_all(
        self, step: int, robots: FleetTable | Sequence[RobotView], controlled: Collection[str] | None = None
    ) -> tuple[Decisions, list[str]]:
        """Moves for step ``step + 1`` of the ``controlled`` robots (all by default) present in the state
        of ``step``; and one warning line per robot entry left out as malformed.

        Returns no decisions for a step already decided.
        """
        raise NotImplementedError

    def decide(
        self, step: int, robots: FleetTable | Sequence[RobotView], controlled: Collection[str] | None = None
    ) -> tuple[list[Decision], list[str]]:
        """:meth:`decide_all`, a :class:`Decision` per robot."""
        decisions, warnings = self.decide_all(step, robots, controlled)
        return decisions.as_list(), warnings


class _OnOneMap(_Decides):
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
        self._last_cells: tuple[list[str], np.ndarray] | None = None  # the previous state's ids and cells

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
        self._last_cells = None

    def decide_all(
        self, step: int, robots: FleetTable | Sequence[RobotView], controlled: Collection[str] | None = None
    ) -> tuple[Decisions, list[str]]:
        if self.builder is None or self.grid is None:
            raise RuntimeError("FleetDecider.decide before set_map")
        warnings: list[str] = []
        if self.last_step is not None:
            if step == self.last_step:
                return Decisions.none(step + 1), warnings
            if step < self.last_step:
                warnings.append(f"fleet step went back from {self.last_step} to {step}: a new episode, memories reset")
                self.runner.reset(list(self._goals))
                self._goals.clear()
                self._last_cells = None
        self.last_step = step

        ids, cells, goals = read_entries(self.grid, FleetTable.of(robots), warnings)
        mine = _controlled_rows(ids, controlled)
        keys = [ids[i] for i in mine]
        present = set(keys)
        gone = [rid for rid in self._goals if rid not in present]
        goal_of = dict(zip(keys, map(tuple, goals[mine].tolist())))
        changed = [rid for rid, g in goal_of.items() if rid in self._goals and self._goals[rid] != g]
        self.runner.reset(gone + changed)
        for rid in gone:
            del self._goals[rid]
        self._goals.update(goal_of)
        if not keys:
            return Decisions.none(step + 1), warnings
        maps, vectors = self.builder.build(cells, goals, agents=mine)
        valid = None
        if self.filter_moves:
            valid = valid_action_masks(self.grid, cells, self._previous_cells(ids, cells), agents=mine)
        self._last_cells = (ids, cells)
        actions, probs = self.runner.decide(keys, maps, vectors, step=step, valid=valid)
        return Decisions(step + 1, keys, actions, probs), warnings

    def _previous_cells(self, ids: list[str], cells: np.ndarray) -> np.ndarray:
        """Each robot's cell in the previous state (the action filter's "previous"), its cell now if it was
        not in it."""
        if self._last_cells is None:
            return cells
        last_ids, last_cells = self._last_cells
        if last_ids == ids:
            return last_cells
        last = dict(zip(last_ids, map(tuple, last_cells.tolist())))
        return np.array([last.get(rid, c) for rid, c in zip(ids, map(tuple, cells.tolist()))]).reshape(-1, 2)


class DistanceDecider(_OnOneMap):
    """The stand-in for the policy that needs no model: each robot asks for its move along a shortest path to
    its goal (of equals, one into a cell no robot stands on, then the lowest action id; STAY on the goal) and
    states no preference among the others (uniform probabilities).

    The sim's shield ranks a robot's cells in PIBT's classes (closer, stay, farther), its probabilities ordering
    each and true distance breaking their ties, so under ``step_resolution: shield`` the fleet steps as plain
    PIBT: the same moves from the same states, whatever model is shipped.  Under ``random_order`` the asks
    execute as sent, and two robots that face each other in a corridor wait for ever.
    """

    PROBABILITIES = np.full(NUM_ACTIONS, 1.0 / NUM_ACTIONS, dtype=np.float32)

    def __init__(self) -> None:
        self.last_step: int | None = None

    def decide_all(
        self, step: int, robots: FleetTable | Sequence[RobotView], controlled: Collection[str] | None = None
    ) -> tuple[Decisions, list[str]]:
        if self.grid is None:
            raise RuntimeError("DistanceDecider.decide before set_map")
        warnings: list[str] = []
        if step == self.last_step:
            return Decisions.none(step + 1), warnings
        self.last_step = step
        ids, cells, goals = read_entries(self.grid, FleetTable.of(robots), warnings)
        mine = _controlled_rows(ids, controlled)
        if not mine:
            return Decisions.none(step + 1), warnings
        h, w = self.grid.shape
        tables = distance_cache(self.grid).tables
        pos, goal = cells[mine], goals[mine]
        targets = pos[:, None, :] + DELTAS[None, :, :]  # (k, 5, 2): each action's cell, STAY's the robot's own
        x, y = targets[..., 0], targets[..., 1]
        inside = (x >= 0) & (x < w) & (y >= 0) & (y < h)
        v = np.where(inside, y * w + x, 0)
        d = tables.values((goal[:, 1] * w + goal[:, 0]).tolist(), tables.slot[v])
        d[~inside | self.grid.ravel()[v]] = INF
        # Of equally short moves, one into a cell no robot stands on: a physical robot makes only the move it
        # asked for, so it must not wait behind a robot parked on its goal when a way round is as short.
        taken = np.isin(v, cells[:, 1] * w + cells[:, 0])
        taken[:, STAY] = False
        actions = (2 * d + taken).argmin(axis=1)  # the first of equals; STAY where no move gets closer
        probabilities = np.tile(self.PROBABILITIES, (len(mine), 1))
        return Decisions(step + 1, [ids[i] for i in mine], actions.astype(np.int64), probabilities), warnings


def _controlled_rows(ids: list[str], controlled: Collection[str] | None) -> list[int]:
    """The rows of ``ids`` among ``controlled`` (all of them for None)."""
    if controlled is None:
        return list(range(len(ids)))
    wanted = controlled if isinstance(controlled, (set, frozenset)) else set(controlled)  # a list's `in`: 12 ms
    return [i for i, rid in enumerate(ids) if rid in wanted]


class SharedDecider(_Decides):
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
        self._decided: dict[int, tuple[Decisions, dict[str, int]]] = {}  # step -> its decisions, row by robot

    @property
    def has_map(self) -> bool:
        return self.decider.has_map

    def set_map(self, grid: np.ndarray) -> bool:
        return self.decider.set_map(grid)

    def decide_all(
        self, step: int, robots: FleetTable | Sequence[RobotView], controlled: Collection[str] | None = None
    ) -> tuple[Decisions, list[str]]:
        """:meth:`FleetDecider.decide_all` for ``controlled`` (a member's robots); the warnings go to the
        member that decided the step for all."""
        warnings: list[str] = []
        if step not in self._decided:
            table = FleetTable.of(robots)
            members = [rid for rid, p in zip(table.robot_ids, table.planners) if rid in self.members and p != RESCUE]
            decisions, warnings = self.decider.decide_all(step, table, members)
            self._decided = {k: v for k, v in self._decided.items() if k == step - 1}
            self._decided[step] = (decisions, {rid: i for i, rid in enumerate(decisions.robot_ids)})
        decisions, row = self._decided[step]
        wanted = decisions.robot_ids if controlled is None else controlled
        return decisions.rows([row[rid] for rid in wanted if rid in row]), warnings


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
        decisions, _ = decider.decide(sim.step, [RobotView(r.robot_id, r.cell, r.goal) for r in sim.state()])
        for d in decisions:
            sim.submit_move(d.robot_id, d.step, d.action, source=source, probabilities=d.probabilities)
        sim.advance()
    return sim.summary()
