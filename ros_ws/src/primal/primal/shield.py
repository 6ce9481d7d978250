"""The collision shield: one conflict-free joint step from every agent's own action preferences.

The paper's step rule executes the agents' chosen moves one after another in
a random order and fails a move into a cell that is occupied at that moment;
in a crowd that deadlocks.  The shield instead resolves the whole step at
once by PIBT's priority inheritance (:mod:`primal.planners.pibt`), with each
agent ranking its candidate cells by its *own* action distribution: CS-PIBT,
after Veerapaneni, Wang, Ren, Jakobsson, Li & Likhachev, "Improving Learnt
Local MAPF Policies with Heuristic Search" (ICAPS 2024).  An agent that wants
a cell held by an undecided agent lends it its priority, and that agent must
make room first or the asker takes its next choice.

The ranking.  An agent's cells come in PIBT's classes (closer to the goal,
staying, farther), each class in the order of the agent's probabilities:
the policy chooses among the moves that bring it closer, and waits or
detours only where those are taken.  A robot that sends a bare move (no
distribution) gets the move it asked for first.  Measured on POGEMA's maps
against ranking every cell by probability alone (CS-PIBT as published) and
against letting a move the policy is confident of (half of its probability)
come first, wait or detour, this solves more and reaches more goals
(docs/crowds.md, docs/lifelong.md).  PIBT's swap technique applies to every
agent.

Priorities are PIBT's: the steps since an agent was last on its goal, plus a
fixed random fraction that breaks ties.  An agent with a distribution ranks
the cells closer to its goal first, so PIBT's progress guarantee (the agent
of highest priority gets one step closer to its goal) holds for it; a robot's
bare move may wait or detour however long it has waited.  So an agent that
has been off its goal for ``patience`` steps or more ranks as PIBT does, its
tie-breaks (free cells first) in place of the policy's order, and the top
agent of a stuck team makes progress again.  An agent on its goal stays there unless
pushed, as in PIBT (a robot's bare move off it excepted).  An agent next to
its goal steps onto it, as in PIBT, unless it sent a bare move: the policy
was trained where a move straight back was invalid, and a lifelong agent's
new goal is often the cell it just left.
An agent that backed away from a cell by the swap technique may not back
away from that cell again for ``SWAP_MEMORY`` steps: without that memory, a
top agent whose goal is held by an agent that wants to pass it backs away
and returns every other step, and never arrives.  An agent pushed by another
takes, among cells as near its own goal, the one farthest from the
pusher's goal: two agents whose goals lie side by side otherwise push each
other off them in turn.  With
``patience=0`` every agent ranks by distance and the shield is plain PIBT
(with the swap technique), the heuristic baseline any learned ranking must
beat.

With a :class:`~primal.guidance.CongestionGuidance` the distances that rank
and the progress guarantee are its congestion-weighted ones, remade from the
cells the team has used (``advance`` counts them).

The joint move has no two agents on one cell, no swaps and no rotations, so
it executes in PRIMAL's gridworld, one move at a time, in the leader-first
order :meth:`StepShield.resolve` returns.  Agents listed as ``fixed`` stay
and are obstacles to the rest (robots whose move is missing or that are
held); ``planned`` agents make the move a complete planner gave them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from .grid import DELTAS, NUM_ACTIONS, STAY, Actions
from .guidance import CongestionGuidance
from .planners.astar import DistanceTables, distance_cache, table_values
from .planners.pibt import PIBT, leader_first_order

DEFAULT_PATIENCE = 8  # steps off its goal after which an agent ranks by true distance
SWAP_MEMORY = 4  # steps during which an agent that backed away from a cell by the swap technique may not again


class StepShield:
    """The shield for one team on one map: goals, distance tables and priorities carried across steps.

    ``grid`` is bool ``[y, x]`` (True = obstacle), cells are ``(x, y)``;
    ``seed`` drives the priorities' tie-break and PIBT's random choices.
    """

    def __init__(
        self,
        grid: np.ndarray,
        goals: Sequence,
        *,
        seed: int = 0,
        patience: int = DEFAULT_PATIENCE,
        swap: bool = True,
        waited: Sequence[int] | None = None,
        guidance: CongestionGuidance | None = None,
    ):
        if patience < 0:
            raise ValueError(f"patience must be at least 0, got {patience}")
        self.grid = np.asarray(grid, dtype=bool)
        self.cache = distance_cache(self.grid)
        self.guidance = guidance
        self.patience = int(patience)
        self.swap = swap
        self.seed = int(seed)
        self._tie = np.random.default_rng(seed).random(len(goals)) if len(goals) else np.zeros(0)
        # Steps since each agent was last on its goal (a team carried over from another shield may bring its own).
        self.waited = np.zeros(len(goals), dtype=np.int64) if waited is None else np.array(waited, dtype=np.int64)
        if len(self.waited) != len(goals):
            raise ValueError(f"{len(self.waited)} waiting times for a team of {len(goals)}")
        self.steps = 0  # steps counted by advance()
        self.backed: dict[int, tuple[int, int]] = {}  # agent -> (flat cell it backed away from, step)
        self._backing: list[tuple[int, int]] = []  # the last resolved step's back-offs, counted by advance()
        self.set_goals(goals)

    def set_goals(self, goals: Sequence | np.ndarray) -> None:
        """New goals for the team (same agents); an agent whose goal changed starts waiting afresh."""
        # A copy: a caller that updates its goals array in place (the world's) must still show the change here.
        goals = np.array(goals, dtype=np.int64).reshape(-1, 2)
        if len(goals) != len(self.waited):
            raise ValueError(f"{len(goals)} goals for a team of {len(self.waited)}")
        old = getattr(self, "goals", None)
        if old is not None:
            self.waited[np.any(old != goals, axis=1)] = 0
        self.goals = goals
        self._goal_cells = goals[:, 1] * self.cache.width + goals[:, 0]
        # No tables yet: resolve() fetches them for its step only, so the map's store bounds their memory.
        self._pibt = PIBT(
            self.cache, self._goal_cells.tolist(), [], seed=self.seed, swap=self.swap, rotations=False, make_way=True
        )

    @property
    def tables(self) -> DistanceTables | CongestionGuidance:
        """The distances the shield ranks by: the guidance's, else the map's true ones."""
        return self.guidance if self.guidance is not None else self.cache.tables

    def priorities(self) -> np.ndarray:
        """float (n,): each agent's priority now (higher decides first)."""
        return self.waited + self._tie

    def resolve(
        self,
        positions: Sequence | np.ndarray,
        probabilities: np.ndarray | None,
        chosen: Actions | None = None,
        fixed: Sequence[int] = (),
        planned: Mapping[int, Sequence[int]] | None = None,
    ) -> tuple[np.ndarray, list[int]] | None:
        """The executed actions (int (n,)) and a leader-first execution order for one step; call
        :meth:`advance` once it has been executed.

        ``probabilities`` (float (n, 5), by action id; None: rank every agent
        by true distance) may hold anything: NaN, negative or all-zero rows
        are read as "no preference", which ranks by true distance.
        ``chosen`` (int (n,)) is the action each agent asked for: it comes
        first in the ranking of an agent whose row gives no distribution (a
        robot's bare move, see :meth:`_rank`).  ``fixed`` agents stay;
        ``planned`` maps agents to the cell they must reach (a neighbour or
        their own: a complete planner's move).  None when the planned moves
        conflict among themselves or with the fixed agents.  Every agent is
        assumed to stand on a free cell of the map.
        """
        pos = np.asarray(positions, dtype=np.int64).reshape(-1, 2)
        n = len(pos)
        if n != len(self.goals):
            raise ValueError(f"{n} positions for a team of {len(self.goals)}")
        w = self.cache.width
        config = (pos[:, 1] * w + pos[:, 0]).tolist()
        held = {int(i): config[int(i)] for i in fixed}
        held.update({int(i): int(c[1]) * w + int(c[0]) for i, c in (planned or {}).items()})
        # One fetch a step: a guidance's remake computes a chunk of its tables on each.
        tables = self.tables.tables(self._pibt.goals)
        self._pibt.dists = [t.data for t in tables]
        try:
            self._pibt.preferences = self._rank(pos, probabilities, chosen, held, tables)
            self._pibt.no_swap = {
                i for i, (c, s) in self.backed.items() if config[i] == c and self.steps - s <= SWAP_MEMORY
            }
            order = np.argsort(-self.priorities(), kind="stable").tolist()
            nxt = self._pibt.step(config, order, sorted(held.items()))
        finally:
            self._pibt.dists = []
        if nxt is None:
            return None
        self._backing = [(i, config[i]) for i in self._pibt.backed_off if nxt[i] != config[i]]
        nxt_arr = np.asarray(nxt, dtype=np.int64)
        dx = nxt_arr % w - pos[:, 0]
        dy = nxt_arr // w - pos[:, 1]
        actions = np.zeros(n, dtype=np.int64)
        for a in range(1, NUM_ACTIONS):
            actions[(dx == DELTAS[a, 0]) & (dy == DELTAS[a, 1])] = a
        if (np.abs(dx) + np.abs(dy) > 1).any():
            return None  # a planned cell that is not a neighbour
        exec_order = leader_first_order(config, nxt)
        if exec_order is None:  # rotations: PIBT excludes them, planned moves may not
            return None
        return actions, exec_order

    def advance(self, positions: Sequence | np.ndarray, step: int | None = None, observe: bool = True) -> None:
        """Count one executed step (the shield's or anyone's, e.g. a rescue's) from the cells it left the team in;
        ``step``, its number, lets shields that share a guidance count it once there; ``observe`` False leaves
        the guidance's count alone (a step only imagined)."""
        pos = np.asarray(positions, dtype=np.int64).reshape(-1, 2)
        on_goal = np.all(pos == self.goals, axis=1)
        self.waited = np.where(on_goal, 0, self.waited + 1)
        self.backed.update((i, (c, self.steps)) for i, c in self._backing)
        self._backing = []
        self.steps += 1
        if self.guidance is not None and observe:
            self.guidance.observe(pos, step)

    def memory(self) -> tuple:
        """What :meth:`advance` changes (waiting times, back-offs, the step count), for :meth:`recall`: a caller
        that steps an imagined copy of the world restores the shield after it."""
        return self.waited.copy(), dict(self.backed), self.steps

    def recall(self, memory: tuple) -> None:
        """Restore what :meth:`memory` returned."""
        waited, backed, steps = memory
        self.waited, self.backed, self.steps = waited.copy(), dict(backed), steps
        self._backing = []

    def _rank(
        self, pos: np.ndarray, probabilities, chosen, held: dict[int, int], tables: Sequence[np.ndarray]
    ) -> list[list[int] | None]:
        """Each agent's candidate cells, best first, or None (rank by true distance, as PIBT) where it has no
        usable preference, has waited ``patience`` steps, is on its goal or is next to it.

        PIBT's classes, cells closer to the goal, staying, cells farther, each ordered by the agent's
        probabilities (true distance breaking ties); a bare move (an asked action, no distribution) comes
        first, even off the goal or beside it.  ``tables``: each agent's table of the distances the shield
        ranks by."""
        n = len(pos)
        prefs: list[list[int] | None] = [None] * n
        if probabilities is None or self.patience == 0:
            return prefs
        p = np.asarray(probabilities, dtype=np.float64).reshape(n, NUM_ACTIONS)
        p = np.where(np.isfinite(p) & (p > 0), p, 0.0)
        spread = p.sum(axis=1) > 0
        chosen = np.full(n, -1) if chosen is None else np.asarray(chosen, dtype=np.int64).reshape(n)
        asked = (chosen >= 0) & (chosen < NUM_ACTIONS)
        bare = asked & ~spread  # a robot's own decision, kept in first place
        on_goal = np.all(pos == self.goals, axis=1)
        usable = (spread | bare) & (self.waited < self.patience) & (~on_goal | (bare & (chosen != STAY)))
        usable[list(held)] = False
        rows = np.flatnonzero(usable)
        h, w = self.grid.shape
        cells = pos[rows, None, :] + DELTAS[None, :, :]  # (k, 5, 2): each action's cell, STAY's the agent's own
        x, y = cells[..., 0], cells[..., 1]
        inside = (x >= 0) & (x < w) & (y >= 0) & (y < h)
        v = np.where(inside, y * w + x, 0)
        ok = inside & ~self.grid.ravel()[v]
        # An agent with a distribution that is next to its goal steps onto it, as PIBT: a policy trained where
        # a move straight back was invalid often waits when its new goal is the cell it just left.
        beside = (ok[:, 1:] & (v[:, 1:] == self._goal_cells[rows, None])).any(axis=1) & spread[rows]
        keep = ~beside
        rows, v, ok = rows[keep], v[keep], ok[keep]
        d = table_values([tables[i] for i in rows.tolist()], self.tables.slot[v])
        action = np.arange(NUM_ACTIONS)
        first = bare[rows, None] & (action == chosen[rows, None])
        rank = np.select([first, d < d[:, STAY, None], action == STAY], [0, 1, 2], 3)
        rank[~ok] = 4  # not a cell to move to: sorted last and cut off
        # Sorted by (rank, -probability, distance, cell); the cells are distinct, so the order is total.
        best = np.lexsort((v, d, -p[rows], rank), axis=1)
        ranked = np.take_along_axis(v, best, axis=1).tolist()
        for i, cells_i, k in zip(rows.tolist(), ranked, ok.sum(axis=1).tolist()):
            prefs[i] = cells_i[:k]
        return prefs


def pibt_rollout(grid: np.ndarray, starts: Sequence, goals: Sequence, max_steps: int, seed: int = 0):
    """Plain PIBT (true-distance ranking, swap technique) rolled out one step at a time in the gridworld:
    the heuristic baseline of the shield.  Returns ``(solved, steps, paths)``."""
    from .world import GridWorld

    world = GridWorld(grid, starts, goals)
    shield = StepShield(grid, goals, seed=seed, patience=0)
    paths = [[tuple(map(int, p))] for p in world.positions]
    while not world.all_on_goal() and world.t < max_steps:
        actions, order = shield.resolve(world.positions, None)  # type: ignore[misc]  # no planned moves: never None
        world.step(actions, order=order)
        shield.advance(world.positions)
        for path, p in zip(paths, world.positions):
            path.append((int(p[0]), int(p[1])))
    return world.all_on_goal(), world.t, paths
