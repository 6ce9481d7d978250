"""LaCAM: lazy constraints addition search over configurations, PIBT as successor generator.

After Okumura, "LaCAM: search-based algorithm for quick multi-agent
pathfinding" (AAAI 2023), with the engineering of LaCAM* (Okumura, "Improving
LaCAM for scalable eventually optimal multi-agent pathfinding", IJCAI 2023):
re-pushing known configurations, dynamic priorities and PIBT's swap
technique (:mod:`primal.planners.pibt`).

High level: a depth-first search over joint configurations (one cell per
agent).  A node does not list its successors; it holds a queue of *low-level
constraints*, partial assignments "agent ``order[0]`` goes to cell ``a``,
``order[1]`` to ``b``, ...", explored breadth first and created lazily: each
time a node is at the top of the stack, its next constraint is taken, its
children (the next agent in ``order`` fixed to each of its 5 cells) are
queued, and PIBT builds a successor obeying it.  The empty constraint comes
first, so the first successor is plain PIBT's, and search mostly follows PIBT.

Completeness: a node's constraint tree ends with every agent fixed, so every
configuration one step away is eventually generated; a node leaves the stack
only once its tree is empty.  The space of configurations is finite, so the
search ends, with a plan if the goal configuration is reachable and with
``no_solution`` when the stack empties.  A known configuration met again is
pushed back on the stack (LaCAM*), which lets the search continue from it
instead of exhausting the current node's constraints; completeness is kept
(a node with constraints left is never dropped).  Each connected region of
the map is searched on its own (agents of different regions never meet), so
a small pocket without solution is proved so quickly however large the rest.

The rules are the standard MAPF ones that :func:`primal.plans.validate_plan`
checks: no vertex conflicts, no swaps, following allowed.  ``rotations=False``
also forbids cyclic moves, which PRIMAL's gridworld cannot execute; the
search is then complete for that model (every step can be executed there in
leader-first order).

The plan is the first one found (no refinement towards optimal costs).
"""

from __future__ import annotations

import random
from array import array
from collections import deque

import numpy as np

from .astar import distance_cache
from .base import Budget, PlanResult, Timeout, check_instance, gc_paused
from .pibt import PIBT, distance_views


class _Node:
    """A configuration of the high-level search.

    Per-agent data are typed arrays (a few bytes an agent, where tuples of
    Python ints cost about 36) and the constraints are tuples of ints: both
    stay out of the cyclic garbage collector's view, whose full passes would
    otherwise grow with the search and with everything else the process holds.
    """

    __slots__ = ("config", "parent", "priority", "order", "tree")

    def __init__(self, config: array, parent: _Node | None, priority: list[float]):
        self.config = config
        self.parent = parent
        self.priority = array("d", priority)
        # Decide (and constrain) agents by decreasing priority.
        self.order = array("i", sorted(range(len(config)), key=priority.__getitem__, reverse=True))
        # Low-level constraints, flat (agent, cell, agent, cell, ...) in ``order``; the root is empty.
        self.tree: deque = deque([()])


@gc_paused
def plan(
    grid: np.ndarray,
    starts,
    goals,
    time_limit: float = 60.0,
    seed: int = 0,
    swap: bool = True,
    rotations: bool = True,
    tables=None,
    **_opts,
) -> PlanResult:
    """A plan for every agent (not optimal), ``no_solution`` or ``timeout`` within ``time_limit`` s.

    ``seed`` drives tie-breaking and the order of low-level constraints;
    ``swap`` enables PIBT's swap technique; ``rotations=False`` forbids
    cyclic moves (for execution in PRIMAL's gridworld).  ``expanded`` counts
    configurations generated.  ``tables`` (an object with ``tables(goals)``, as
    :class:`~primal.guidance.CongestionGuidance`) gives the distances PIBT ranks
    by and the search's priorities start from; default the map's true distances.
    """
    budget = Budget(time_limit)
    grid = np.asarray(grid, dtype=bool)
    starts, goals = check_instance(grid, starts, goals)
    cache = distance_cache(grid)
    s = [cache.index(c) for c in starts]
    g = [cache.index(c) for c in goals]
    comp = cache.component
    if any(comp[a] != comp[b] for a, b in zip(s, g)):
        return PlanResult(False, "no_solution", [], budget.elapsed(), 0)
    # Agents in different connected regions never meet: each region is its own
    # problem, searched alone, smallest first, so that a small pocket without
    # solution is proved so in its own tiny configuration space.
    regions: dict[int, list[int]] = {}
    for i, v in enumerate(s):
        regions.setdefault(comp[v], []).append(i)
    paths: list[list] = [[] for _ in s]
    expanded = 0
    try:
        dists = distance_views(cache, g, budget) if tables is None else [t.data for t in tables.tables(g)]
        for members in sorted(regions.values(), key=len):
            explored: dict[bytes, _Node] = {}
            sub_goals = [g[i] for i in members]
            sub_dists = [dists[i] for i in members]
            generator = PIBT(cache, sub_goals, sub_dists, seed=seed, swap=swap, rotations=rotations)
            try:
                configs = _search(
                    generator,
                    array("i", [s[i] for i in members]),
                    array("i", sub_goals),
                    sub_dists,
                    explored,
                    random.Random(seed + 1),
                    budget,
                )
            finally:
                expanded += len(explored)
            if configs is None:
                return PlanResult(False, "no_solution", [], budget.elapsed(), expanded)
            for k, i in enumerate(members):
                cost = len(configs) - 1
                while cost > 0 and configs[cost - 1][k] == g[i]:
                    cost -= 1
                paths[i] = [cache.cell(q[k]) for q in configs[: cost + 1]]
    except Timeout:
        return PlanResult(False, "timeout", [], budget.elapsed(), expanded)
    return PlanResult(True, None, paths, budget.elapsed(), expanded)


def _search(generator: PIBT, start, goal, dists, explored, rng: random.Random, budget: Budget):
    """The configurations from ``start`` to ``goal``, or None when the goal is unreachable.

    ``explored`` maps a configuration's bytes to its node."""
    n = len(start)
    goal_key = goal.tobytes()
    nbrs = generator.nbrs
    # PIBT's priorities: the integer part counts steps spent off goal, the
    # fraction (initial distance, normalised) breaks ties towards far agents.
    slot = generator.slot
    far = max((dists[i][slot[start[i]]] for i in range(n)), default=0) + 1
    root = _Node(start, None, [dists[i][slot[start[i]]] / far for i in range(n)])
    explored[start.tobytes()] = root
    if start == goal:
        return [start]
    stack = [root]
    while stack:
        budget.check()
        node = stack[-1]
        tree = node.tree
        if not tree:
            stack.pop()
            continue
        low = tree.popleft()
        depth = len(low) // 2
        if depth < n:
            i = node.order[depth]
            v = node.config[i]
            cells = list(nbrs[v])
            cells.append(v)
            rng.shuffle(cells)
            tree.extend(low + (i, u) for u in cells)
        moved = generator.step(node.config, node.order, list(zip(low[::2], low[1::2])))
        if moved is None:
            continue
        config = array("i", moved)
        key = config.tobytes()
        known = explored.get(key)
        if known is not None:
            stack.append(known)
            continue
        priority = [p + 1.0 if c != t else p - int(p) for c, t, p in zip(moved, goal, node.priority)]
        child = _Node(config, node, priority)
        explored[key] = child
        if key == goal_key:
            out = []
            while child is not None:
                out.append(child.config)
                child = child.parent
            out.reverse()
            return out
        stack.append(child)
    return None
