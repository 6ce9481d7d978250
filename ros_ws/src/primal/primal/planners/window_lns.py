"""Windowed MAPF-LNS: a lifelong team's next ``horizon`` steps, planned jointly and improved until time runs out.

RHCR (Li, Tinka, Kiesel, Durham, Kumar & Koenig, "Lifelong multi-agent path
finding in large-scale warehouses", AAAI 2021) plans only a window of the
future, collision-free, and replans every few steps as goals change; WPPL
(Jiang, Zhang, Veerapaneni & Li, "Scaling lifelong multi-agent path finding to
more realistic settings", SoCS 2024, the League of Robot Runners' winner)
fills that window with PIBT and improves it by large neighbourhood search
(Li, Chen, Harabor, Stuckey & Koenig, "Anytime multi-agent path finding via
large neighborhood search", IJCAI 2021).  This module is that scheme:

* the first plan is PIBT rolled out ``horizon`` steps (swap technique, no
  rotations, ranking by the given tables, the congestion guidance's say);
* an agent's cost is the step it first stands on its goal, or, if it does
  not arrive within the window, ``horizon`` plus its true distance left at
  the window's end (a lifelong agent gets its next goal on arrival, so the
  steps after it are free);
* a round removes a few agents' paths (a neighbourhood), replans them one by
  one in random order by space-time A* on that cost round the others' paths
  (no shared cell, no swap), and keeps the new paths if their cost is not
  higher and no step of them closes a rotation (PRIMAL's gridworld executes
  moves one at a time, so a cycle of agents each entering the next one's cell
  cannot happen there).

Neighbourhoods, chosen adaptively by how much each kind has improved lately
(ALNS): a delayed agent and the agents standing on its shortest way, or the
agents passing near one junction of the map.

The plan is valid throughout: every round keeps or restores a conflict-free
plan, so the search can stop at any time.
"""

from __future__ import annotations

import heapq
import random
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..grid import Cell
from .astar import INF, distance_cache
from .base import Budget, gc_paused
from .pibt import PIBT

DEFAULT_HORIZON = 16  # steps planned
DEFAULT_NEIGHBOURHOOD = 8  # agents replanned a round
_KINDS = ("delayed", "junction")


@dataclass
class WindowPlan:
    """``configs[t][i]``: agent ``i``'s cell (x, y) at step ``t`` of the window, ``t = 0`` the start."""

    configs: list[list[Cell]]
    initial_cost: int  # the PIBT rollout's summed cost
    cost: int  # after the search
    rounds: int  # neighbourhoods tried
    accepted: int  # neighbourhoods whose new paths were kept
    runtime_s: float


@gc_paused
def plan(
    grid: np.ndarray,
    starts: Sequence[Cell],
    goals: Sequence[Cell],
    time_limit: float = 1.0,
    horizon: int = DEFAULT_HORIZON,
    seed: int = 0,
    tables=None,
    neighbourhood: int = DEFAULT_NEIGHBOURHOOD,
    priorities: Sequence[float] | None = None,
    max_rounds: int | None = None,
    initial: Sequence[Sequence[Cell]] | None = None,
) -> WindowPlan:
    """The team's next ``horizon`` steps from ``starts`` towards ``goals`` (which may repeat), improved for
    ``time_limit`` seconds.  ``tables`` (an object with ``tables(goals)``, as
    :class:`~primal.guidance.CongestionGuidance`) ranks PIBT's first plan; the cost counts true distances.
    ``priorities`` (higher first, PIBT's: steps since each agent was last on its goal) orders the first plan;
    default the agents' distances to their goals.  ``max_rounds`` stops the search after that many
    neighbourhoods as well: with a time limit it cannot reach, the plan is the same for the same seed.
    ``initial`` (configurations, the first one ``starts``; conflict-free, no swaps, no rotations) begins the first
    plan, PIBT rolling out the rest of the window from its last one: a learned policy's steps, say."""
    if horizon < 1:
        raise ValueError(f"horizon must be at least 1, got {horizon}")
    budget = Budget(time_limit)
    cache = distance_cache(np.asarray(grid, dtype=bool))
    s = [cache.index(c) for c in starts]
    g = [cache.index(c) for c in goals]
    true = [t.data for t in cache.tables.tables(g)]
    ranked = true if tables is None else [t.data for t in tables.tables(g)]
    search = _Search(cache, g, true, horizon, random.Random(seed))
    prefix = [[cache.index(c) for c in config] for config in (initial or [starts])[: horizon + 1]]
    if prefix[0] != s:
        raise ValueError("the initial plan must start from the starts")
    search.rollout(prefix, ranked, seed, priorities)
    initial = sum(search.cost)
    rounds = accepted = 0
    weights = dict.fromkeys(_KINDS, 1.0)
    while budget.left() > 0 and (max_rounds is None or rounds < max_rounds):
        kind = search.rng.choices(_KINDS, [weights[k] for k in _KINDS])[0]
        agents = search.neighbourhood(kind, neighbourhood)
        if not agents:
            weights[kind] = max(weights[kind] * 0.9, 0.05)
            rounds += 1
            continue
        gain = search.improve(agents, budget)
        rounds += 1
        accepted += gain is not None
        # ALNS: a kind's weight follows the cost it has taken off lately.
        weights[kind] = max(0.9 * weights[kind] + 0.1 * (gain or 0), 0.05)
    configs = [[cache.cell(search.paths[i][t]) for i in range(len(s))] for t in range(horizon + 1)]
    return WindowPlan(configs, initial, sum(search.cost), rounds, accepted, budget.elapsed())


class _Search:
    """The window's paths (flat cells, ``horizon + 1`` each), their costs, and who stands where when."""

    def __init__(self, cache, goals: list[int], dists: list, horizon: int, rng: random.Random):
        self.cache, self.goals, self.dists, self.horizon, self.rng = cache, goals, dists, horizon, rng
        self.size = cache.size
        self.slot = cache.tables.slot_list
        self.nbrs = cache.nbrs
        self.occ = [-1] * ((horizon + 1) * self.size)  # t * size + v -> agent, or -1
        self.paths: list[list[int]] = []
        self.cost: list[int] = []
        self.junctions = [v for v in range(cache.size) if cache.free[v] and len(cache.nbrs[v]) >= 3]

    # -- the plan ------------------------------------------------------------

    def rollout(self, prefix: list[list[int]], ranked: list, seed: int, priorities) -> None:
        """The first plan the search improves: ``prefix`` (configurations), then PIBT to the window's end, every
        agent ranking by ``ranked``, by priority as PIBT (the steps since it was last on its goal)."""
        starts, goals = prefix[0], np.asarray(self.goals)
        n = len(starts)
        pibt = PIBT(self.cache, self.goals, ranked, seed=seed, swap=True, rotations=False)
        tie = np.random.default_rng(seed).random(n)
        if priorities is None:
            waited = np.array([self.dists[i][self.slot[v]] for i, v in enumerate(starts)], dtype=np.float64)
        else:
            waited = np.asarray(priorities, dtype=np.float64).copy()
        self.paths = [[config[i] for config in prefix] for i in range(n)]
        for config in prefix[1:]:
            waited = np.where(np.asarray(config) == goals, 0.0, waited + 1.0)
        config = prefix[-1]
        for _ in range(self.horizon + 1 - len(prefix)):
            order = np.argsort(-(waited + tie), kind="stable").tolist()
            nxt = pibt.step(config, order)
            assert nxt is not None, "PIBT without constraints always finds a step"
            for i, v in enumerate(nxt):
                self.paths[i].append(v)
            waited = np.where(np.asarray(nxt) == goals, 0.0, waited + 1.0)
            config = nxt
        self.cost = [self.path_cost(i, p) for i, p in enumerate(self.paths)]
        for i, p in enumerate(self.paths):
            self._place(i, p)

    def path_cost(self, i: int, path: Sequence[int]) -> int:
        """The step ``i`` first stands on its goal, else the horizon plus its distance left at the end."""
        goal = self.goals[i]
        for t in range(1, len(path)):
            if path[t] == goal:
                return t
        return self.horizon + self.dists[i][self.slot[path[-1]]]

    def _place(self, i: int, path: Sequence[int], who: int | None = None) -> None:
        occ, size = self.occ, self.size
        mark = i if who is None else who
        for t, v in enumerate(path):
            occ[t * size + v] = mark

    # -- one round -----------------------------------------------------------

    def improve(self, agents: list[int], budget: Budget) -> int | None:
        """Replan ``agents`` round the others; the cost taken off (0 or more) if kept, None if not."""
        old = {i: self.paths[i] for i in agents}
        for i in agents:
            self._place(i, old[i], -1)
        self.rng.shuffle(agents)
        new: dict[int, list[int]] = {}
        for i in agents:
            path = self._astar(i, old[i][0], budget)
            if path is None:
                break
            new[i] = path
            self._place(i, path)
        before = sum(self.cost[i] for i in agents)
        after = sum(self.path_cost(i, p) for i, p in new.items()) if len(new) == len(agents) else INF
        if after <= before and not self._rotates(new):
            for i, p in new.items():
                self.paths[i] = p
                self.cost[i] = self.path_cost(i, p)
            return before - after
        for i, p in new.items():
            self._place(i, p, -1)
        for i in agents:
            self._place(i, old[i])
        return None

    def _astar(self, i: int, start: int, budget: Budget) -> list[int] | None:
        """Cheapest path of ``horizon`` steps for ``i`` round the placed paths (see the module text), or None
        (the others leave it no way, or time ran out)."""
        size, horizon, occ, nbrs = self.size, self.horizon, self.occ, self.nbrs
        goal, d, slot = self.goals[i], self.dists[i], self.slot
        # State key: (t * size + v) * 2 + arrived.  Heap entries: (f, -t, key, parent key).
        heap = [(d[slot[start]], 0, start * 2, -1)]
        parent: dict[int, int] = {}
        pops = 0
        while heap:
            f, neg_t, key, pkey = heapq.heappop(heap)
            if key in parent:
                continue
            parent[key] = pkey
            t = -neg_t
            if t == horizon:
                path = []
                while key >= 0:
                    path.append((key >> 1) % size)
                    key = parent[key]
                path.reverse()
                return path
            pops += 1
            if not pops & 255 and budget.left() <= 0:
                return None
            arrived = key & 1
            v = (key >> 1) % size
            tn = t + 1
            here_next = occ[tn * size + v]  # who enters v at tn: we may not swap with it
            base = tn * size
            for u in nbrs[v] + (v,):
                if occ[base + u] >= 0:
                    continue
                if here_next >= 0 and u != v and occ[t * size + u] == here_next:
                    continue
                a = arrived or u == goal
                nk = (base + u) * 2 + a
                if nk in parent:
                    continue
                # Cost: the arrival step, or the horizon plus the distance left; f adds what is still owed.
                g = tn if (a and not arrived) else (f if arrived else tn)
                heapq.heappush(heap, (g if a else tn + d[slot[u]], -tn, nk, key))
        return None

    def _rotates(self, new: dict[int, list[int]]) -> bool:
        """Whether some step of the new paths closes a cycle of agents each entering the next one's cell."""
        size, occ = self.size, self.occ
        for i, path in new.items():
            for t in range(1, len(path)):
                if path[t] == path[t - 1]:
                    continue
                # Follow who leaves the cell entered, and where to, back to i or out.
                j, steps = occ[(t - 1) * size + path[t]], 0
                while j >= 0 and j != i and steps <= len(self.paths):
                    pj = new.get(j, self.paths[j])
                    if pj[t] == pj[t - 1]:
                        break
                    j = occ[(t - 1) * size + pj[t]]
                    steps += 1
                if j == i:
                    return True
        return False

    # -- neighbourhoods ------------------------------------------------------

    def neighbourhood(self, kind: str, k: int) -> list[int]:
        if kind == "delayed":
            return self._delayed(k)
        return self._junction(k)

    def _delayed(self, k: int) -> list[int]:
        """A delayed agent, with the agents standing on its shortest way at about the time it would pass."""
        delays = [c - max(self.dists[i][self.slot[p[0]]], 1) for i, (c, p) in enumerate(zip(self.cost, self.paths))]
        late = [i for i, x in enumerate(delays) if x > 0]
        if not late:
            return []
        a = self.rng.choices(late, [delays[i] for i in late])[0]
        d, slot, size, occ = self.dists[a], self.slot, self.size, self.occ
        v = self.paths[a][0]
        found: set[int] = set()
        for t in range(1, self.horizon + 1):
            if d[slot[v]] == 0:
                break
            v = min(self.nbrs[v], key=lambda u: (d[slot[u]], self.rng.random()))
            for dt in (-1, 0, 1):
                if 0 <= t + dt <= self.horizon:
                    j = occ[(t + dt) * size + v]
                    if j >= 0 and j != a:
                        found.add(j)
        others = sorted(found)
        self.rng.shuffle(others)
        return [a, *others[: k - 1]]

    def _junction(self, k: int) -> list[int]:
        """The agents passing within two steps of a random junction during the window."""
        if not self.junctions:
            return []
        c = self.rng.choice(self.junctions)
        w = self.cache.width
        cx, cy = c % w, c // w
        near = [i for i, p in enumerate(self.paths) if any(abs(v % w - cx) + abs(v // w - cy) <= 2 for v in p)]
        self.rng.shuffle(near)
        return near[:k] if len(near) > 1 else []
