"""Single-agent search on the 4-connected grid: true distances, A*, space-time A*.

Internally a cell ``(x, y)`` is the flat index ``v = y * width + x`` of
``grid.ravel()``; searches run on these ints because tuples cost several times
more to hash.  :class:`DistanceCache` holds one map's graph and the BFS
true-distance map of every goal asked for, so the heuristic of all planners is
exact on the static map and repeated queries on one map cost a lookup.
:class:`DistanceTables` holds the same distances compactly, within a byte
budget, for the many goals of a fleet (the observation's path channel, the
shield, PIBT and LaCAM).
"""

from __future__ import annotations

import functools
import heapq
import threading
import time
from collections import OrderedDict, deque
from collections.abc import Collection, Mapping, Sequence

import numpy as np

from ..grid import Cell

INF = 1 << 30  # distance to an unreachable cell; larger than any path


def label_regions(nbrs: Sequence[Sequence[int]], open_cells: Sequence[bool]) -> list[int]:
    """The connected region of each flat cell through open cells (``nbrs[v]``: the neighbours of ``v``),
    numbered 0, 1, ... in order of their first cell; -1 on cells that are not open."""
    labels = [-1] * len(open_cells)
    label = 0
    for v, is_open in enumerate(open_cells):
        if not is_open or labels[v] >= 0:
            continue
        labels[v] = label
        todo = [v]
        while todo:
            for n in nbrs[todo.pop()]:
                if labels[n] < 0 and open_cells[n]:
                    labels[n] = label
                    todo.append(n)
        label += 1
    return labels


class DistanceCache:
    """The free-cell graph of one grid and true-distance maps per goal.

    ``nbrs[v]`` lists the free 4-neighbours of flat cell ``v`` (NORTH, EAST,
    SOUTH, WEST order, as :func:`primal.grid.neighbours`); ``component[v]``
    labels its connected region (-1 for obstacles).
    """

    def __init__(self, grid: np.ndarray):
        grid = np.asarray(grid, dtype=bool)
        self.grid = grid
        self.height, self.width = grid.shape
        self.size = self.height * self.width
        w, h = self.width, self.height
        free = (~grid).ravel().tolist()
        self.free = free
        nbrs: list[tuple[int, ...]] = [()] * self.size
        for v in range(self.size):
            if not free[v]:
                continue
            x, y = v % w, v // w
            out = []
            if y + 1 < h and free[v + w]:
                out.append(v + w)
            if x + 1 < w and free[v + 1]:
                out.append(v + 1)
            if y > 0 and free[v - w]:
                out.append(v - w)
            if x > 0 and free[v - 1]:
                out.append(v - 1)
            nbrs[v] = tuple(out)
        self.nbrs = nbrs
        self.component = label_regions(nbrs, free)
        self._dist: dict[int, list[int]] = {}
        self._tables: DistanceTables | None = None

    def index(self, cell: Cell) -> int:
        return int(cell[1]) * self.width + int(cell[0])

    def cell(self, v: int) -> Cell:
        return (v % self.width, v // self.width)

    def dist(self, goal: int, keep: bool = True) -> list[int]:
        """Flat list of true distances to flat cell ``goal`` (``INF`` where unreachable); ``keep`` caches it."""
        d = self._dist.get(goal)
        if d is None:
            d = [INF] * self.size
            d[goal] = 0
            frontier = deque([goal])
            nbrs = self.nbrs
            while frontier:
                u = frontier.popleft()
                du = d[u] + 1
                for n in nbrs[u]:
                    if d[n] == INF:
                        d[n] = du
                        frontier.append(n)
            if keep:
                self._dist[goal] = d
        return d

    @functools.cached_property
    def dead_ends(self) -> list[bool]:
        """Whether each flat cell is free with one free neighbour (kept: a fleet makes a PIBT at every arrival)."""
        return [len(nb) == 1 for nb in self.nbrs]

    @property
    def tables(self) -> DistanceTables:
        """The map's store of compact distance tables (made on first use), which every planner and observation
        builder of the map shares."""
        if self._tables is None:
            self._tables = DistanceTables(self)
        return self._tables

    def distance(self, a: Cell, b: Cell) -> int | None:
        """Length of a shortest path from ``a`` to ``b`` on the static map, None if none."""
        d = self.dist(self.index(b))[self.index(a)]
        return None if d >= INF else d


# Bytes of distance tables one map's store keeps: 10,000 goals on a 500x500 warehouse take 2.2 GB
# (docs/scale.md); past it the least recently used tables are dropped and searched again when asked for.
DISTANCE_BUDGET = 3 << 30
_BFS_CHUNK = 64  # goals per batched search: bounds its scratch (64 MB on a 500x500 map)
SETTLE_STEPS = 4  # cheapest cell costs a weighted search expands a round (DistanceTables._search_costs)


class DistanceTables:
    """True distances to many goals of one map, compact, in a least-recently-used store of ``budget`` bytes.

    A goal's table lists its distance at every free cell, in flat order
    (``slot[v]`` is the entry of flat cell ``v``), then one more entry, the
    ``slot`` of every blocked cell; uint16, or uint32 for a goal with a
    distance of 0xFFFF or more; the dtype's largest value where the goal
    cannot be reached and in that last entry.  So a 500x500 warehouse's table
    is 223 kB (its 111,400 free cells), against 1 MB for a padded float32 map.

    A table handed out stays valid as long as the caller keeps it, evicted or
    not, so callers fetch the tables of one step and let them go: the store
    then holds at most ``budget`` bytes, and a step more than that.

    With ``costs`` (positive ints by flat cell: the cost of entering it) the
    tables hold the cheapest cost to the goal instead of the step count, found
    by a bucketed Dijkstra search (:mod:`primal.guidance` routes round
    congestion with them); each free cell still has a neighbour that is
    strictly cheaper to the goal, so PIBT's progress argument holds.
    """

    def __init__(self, cache: DistanceCache, budget: int = DISTANCE_BUDGET, costs: np.ndarray | None = None):
        self.budget = budget
        h, w = cache.height, cache.width
        self.width, self.size = w, cache.size
        free = np.flatnonzero(~cache.grid.ravel())
        self.free_cells = len(free)
        self.slot = np.full(cache.size, self.free_cells, dtype=np.int64)
        self.slot[free] = np.arange(self.free_cells)
        self.slot_list: list[int] = self.slot.tolist()  # for per-cell lookups from Python
        # The search runs on the grid padded with a wall, where the neighbours of padded cell p are p +- 1 and
        # p +- (w + 2); ``_padded_free`` is each free cell's padded index, in slot order.
        wp = w + 2
        self._padded_free = (free // w + 1) * wp + free % w + 1
        self._padded_size = (h + 2) * wp
        self._steps = (wp, 1, -wp, -1)
        self._scratch_dtype = np.uint16 if self._padded_size < 0xFFFE else np.uint32
        unseen = np.iinfo(self._scratch_dtype).max
        row = np.full(self._padded_size, unseen - 1, dtype=self._scratch_dtype)  # walls: never entered
        row[self._padded_free] = unseen
        self._scratch_row = row
        self._padded_costs = None
        if costs is not None:
            costs = np.asarray(costs, dtype=np.int64).ravel()
            if costs.shape != (cache.size,) or (costs[free] < 1).any():
                raise ValueError(f"costs must be {cache.size} positive ints, one per cell of the map")
            self._padded_costs = np.zeros(self._padded_size, dtype=np.int64)
            self._padded_costs[self._padded_free] = costs[free]
        self._kept: OrderedDict[int, np.ndarray] = OrderedDict()  # goal -> table, least recently used first
        self.nbytes = 0  # bytes of the tables kept
        self.searched = 0  # tables computed so far (a miss of an evicted table counts again)
        self.search_s = 0.0  # seconds spent computing them

    def tables(self, goals: Sequence[int], budget=None) -> list[np.ndarray]:
        """The table of each flat goal cell, computing the missing ones together; ``budget`` (a planner's
        :class:`~primal.planners.base.Budget`) is checked between chunks of searches."""
        kept = self._kept
        missing = [g for g in dict.fromkeys(goals) if g not in kept]
        found = {g: kept[g] for g in goals if g in kept}
        for g in dict.fromkeys(found):
            kept.move_to_end(g)
        for k0 in range(0, len(missing), _BFS_CHUNK):
            if budget is not None:
                budget.check()
            chunk = missing[k0 : k0 + _BFS_CHUNK]
            t0 = time.perf_counter()
            found.update(zip(chunk, self._search(chunk)))
            self.search_s += time.perf_counter() - t0
            self.searched += len(chunk)
            for g in chunk:
                kept[g] = found[g]
                self.nbytes += found[g].nbytes
            while self.nbytes > self.budget and kept:
                self.nbytes -= kept.popitem(last=False)[1].nbytes
        return [found[g] for g in goals]

    def __contains__(self, goal: int) -> bool:
        return goal in self._kept

    def values(self, goals: Sequence[int], slots: np.ndarray) -> np.ndarray:
        """int64 distances to ``goals[k]`` at the entries ``slots[k]`` (any shape per goal; ``INF`` where the
        goal cannot be reached and at the blocked cells' entry)."""
        return table_values(self.tables(goals), slots)

    def _search(self, goals: Sequence[int]) -> list[np.ndarray]:
        """One breadth-first search of all ``goals`` at once, each in its own block of padded cells."""
        if self._padded_costs is not None:
            return self._search_costs(goals)
        w, n = self.width, len(goals)
        unseen = np.iinfo(self._scratch_dtype).max
        dist = np.tile(self._scratch_row, n)
        front = np.arange(n, dtype=np.int64) * self._padded_size
        front += [(g // w + 1) * (w + 2) + g % w + 1 for g in goals]
        front = front[dist[front] == unseen]  # a goal on a blocked cell reaches nothing
        dist[front] = 0
        d = 0
        while front.size:
            d += 1
            layer = []
            # One direction at a time: a shift of a duplicate-free frontier has no duplicates, and cells claimed
            # by an earlier direction are filtered out, so the next frontier needs no deduplication.
            for s in self._steps:
                c = front + s
                c = c[dist[c] == unseen]
                dist[c] = d
                layer.append(c)
            front = np.concatenate(layer)
        tables = np.empty((n, self.free_cells + 1), dtype=self._scratch_dtype)
        tables[:, :-1] = dist.reshape(n, self._padded_size)[:, self._padded_free]
        tables[:, -1] = unseen
        longest = np.where(tables == unseen, 0, tables).max(axis=1)
        # Each its own copy (a view would keep the chunk's block alive); casting unseen to uint16 keeps it the
        # largest value.
        return [t.astype(np.uint16 if m < 0xFFFF else np.uint32) for t, m in zip(tables, longest)]

    def _search_costs(self, goals: Sequence[int]) -> list[np.ndarray]:
        """Dijkstra's search of all ``goals`` at once, searching backwards (a cell's entry is the cost of the
        cells entered on its cheapest way to the goal) and expanding a window of costs a round: the costs are
        small ints, so a round expands many cells of every goal with a few array operations.  The window is
        ``SETTLE_STEPS`` times the cheapest cell's cost, wider than the costs that are surely final: an entry
        improved later is queued again (label correcting), so the tables are exact, in fewer rounds (32 goals'
        of a 64x64 city: 39 ms against 50 with the window of final costs only)."""
        assert self._padded_costs is not None
        w, n, size = self.width, len(goals), self._padded_size
        unreached = np.iinfo(np.int64).max
        dist = np.where(self._scratch_row == self._scratch_row.max(), unreached, -1)  # walls -1: never improved
        dist = np.tile(dist, n)
        costs = np.tile(self._padded_costs, n)
        start = np.arange(n, dtype=np.int64) * size
        start += [(g // w + 1) * (w + 2) + g % w + 1 for g in goals]
        start = start[dist[start] == unreached]
        dist[start] = 0
        step = int(self._padded_costs[self._padded_free].min(initial=1))
        # The queue: cells and the cost each was reached at (an entry improved later is stale and skipped).
        q_cells, q_cost = start, np.zeros(len(start), dtype=np.int64)
        while q_cells.size:
            low = q_cost.min()
            now = q_cost < low + step * SETTLE_STEPS
            cells, d = q_cells[now], q_cost[now]
            q_cells, q_cost = q_cells[~now], q_cost[~now]
            fresh = dist[cells] == d
            cells, d = cells[fresh], d[fresh]
            cells, first = np.unique(cells, return_index=True)
            d = d[first]
            reach = d + costs[cells]  # a neighbour's way through a cell costs entering it
            found_cells, found_cost = [q_cells], [q_cost]
            for s in self._steps:
                nb = cells + s
                better = reach < dist[nb]
                nb, cost = nb[better], reach[better]
                np.minimum.at(dist, nb, cost)
                found_cells.append(nb)
                found_cost.append(cost)
            q_cells, q_cost = np.concatenate(found_cells), np.concatenate(found_cost)
        tables = dist.reshape(n, size)[:, self._padded_free]
        out = []
        for t in tables:
            m = t[t != unreached].max(initial=0)
            dtype = np.uint16 if m < 0xFFFF else np.uint32
            row = np.full(self.free_cells + 1, np.iinfo(dtype).max, dtype=dtype)
            row[:-1] = np.where(t == unreached, np.iinfo(dtype).max, t)
            out.append(row)
        return out


def table_values(tables: Sequence[np.ndarray], slots: np.ndarray) -> np.ndarray:
    """int64 entries ``slots[k]`` of ``tables[k]`` (any shape per table), ``INF`` where a table has its dtype's
    largest value (an unreachable goal, the blocked cells' entry)."""
    out = np.empty(slots.shape, dtype=np.int64)
    for k, table in enumerate(tables):
        out[k] = table[slots[k]]
    largest = np.array([0xFFFF if t.dtype == np.uint16 else 0xFFFFFFFF for t in tables])  # uint16 or uint32
    out[out == largest.reshape(-1, *[1] * (slots.ndim - 1))] = INF
    return out


_CACHES: OrderedDict[tuple, DistanceCache] = OrderedDict()
_CACHE_SLOTS = 8
_CACHES_LOCK = threading.Lock()  # CBS's prover thread shares the caches


def distance_cache(grid: np.ndarray) -> DistanceCache:
    """The shared :class:`DistanceCache` of ``grid`` (one per distinct map, LRU of 8)."""
    grid = np.asarray(grid, dtype=bool)
    key = (grid.shape, grid.tobytes())
    with _CACHES_LOCK:
        cache = _CACHES.get(key)
        if cache is not None:
            _CACHES.move_to_end(key)
            return cache
    cache = DistanceCache(grid)
    with _CACHES_LOCK:
        cache = _CACHES.setdefault(key, cache)
        while len(_CACHES) > _CACHE_SLOTS:
            _CACHES.popitem(last=False)
    return cache


def astar(
    grid: np.ndarray,
    start: Cell,
    goal: Cell,
    blocked: Collection[Cell] = frozenset(),
    heuristic: DistanceCache | None = None,
) -> list[Cell] | None:
    """A shortest 4-connected path ``start`` .. ``goal``, or None if there is none.

    ``blocked`` cells (e.g. other agents' current cells) are extra obstacles;
    ``start`` itself never counts as blocked.  The heuristic is the true
    distance on the static map (``heuristic``, by default the shared cache of
    ``grid``), exact without ``blocked`` and admissible with it.
    """
    cache = heuristic if heuristic is not None else distance_cache(grid)
    s, g = cache.index(start), cache.index(goal)
    if not (cache.free[s] and cache.free[g]):
        return None
    dist = cache.dist(g)
    if dist[s] >= INF:
        return None
    blocked_v = {cache.index(c) for c in blocked} - {s}
    if g in blocked_v:
        return None
    nbrs = cache.nbrs
    if not blocked_v:
        # The distance map is exact: descend it.
        path = [s]
        v = s
        while v != g:
            v = next(n for n in nbrs[v] if dist[n] == dist[v] - 1)
            path.append(v)
        return [cache.cell(v) for v in path]
    parent = {s: -1}
    best = {s: 0}
    heap = [(dist[s], 0, s)]
    while heap:
        _, neg_g, v = heapq.heappop(heap)
        gv = -neg_g
        if gv > best[v]:
            continue
        if v == g:
            path = [v]
            while parent[v] >= 0:
                v = parent[v]
                path.append(v)
            return [cache.cell(u) for u in reversed(path)]
        gn = gv + 1
        for n in nbrs[v]:
            if n in blocked_v or dist[n] >= INF:
                continue
            if gn < best.get(n, INF):
                best[n] = gn
                parent[n] = v
                heapq.heappush(heap, (gn + dist[n], -gn, n))
    return None


class Constraints:
    """What a space-time path must avoid, in flat cells.

    ``vertex``: ``(v, t)`` pairs the agent may not occupy; ``edge``:
    ``(u, v, t)`` moves ``u -> v`` arriving at ``t`` it may not make;
    ``parked``: cell -> time from which it is blocked for good (an agent of
    higher priority resting on its goal).
    """

    __slots__ = ("vertex", "edge", "parked")

    def __init__(
        self,
        vertex: Collection[tuple[int, int]] = (),
        edge: Collection[tuple[int, int, int]] = (),
        parked: Mapping[int, int] | None = None,
    ):
        self.vertex = set(vertex)
        self.edge = set(edge)
        self.parked = dict(parked or {})


def space_time_astar(
    cache: DistanceCache,
    start: int,
    goal: int,
    constraints: Constraints | None = None,
    conflict_table: tuple[Mapping[int, int], Mapping[int, int]] | None = None,
    budget=None,
) -> list[int] | None:
    """Earliest-arrival path of flat cells, timestep 0 at ``start``, or None.

    The path ends at the first time ``T`` the agent can reach ``goal`` and stay
    there for good: no vertex constraint on ``goal`` at any ``t >= T`` and no
    parking on it.  Past the last constrained timestep ``Tc`` the problem is
    static, so states ``(v, t > Tc)`` are merged into ``(v, Tc + 1)``: the
    state space is finite and the search ends with None when no path exists.

    ``conflict_table`` = (occupancy ``t * size + v -> count`` of other agents,
    cell -> time from which another agent rests on it) breaks ties among
    equal-cost paths towards fewer conflicts with those agents.
    """
    c = constraints if constraints is not None else Constraints()
    size = cache.size
    dist = cache.dist(goal)
    if dist[start] >= INF or goal in c.parked:
        return None
    vertex = {t * size + v for v, t in c.vertex}
    edge = {(t * size + u) * size + v for u, v, t in c.edge}
    parked = c.parked
    horizon = max(
        max((t for _, t in c.vertex), default=0),
        max((t for _, _, t in c.edge), default=0),
        max(parked.values(), default=0),
    )
    goal_free_from = max((t for v, t in c.vertex if v == goal), default=-1) + 1
    occ, rest = conflict_table if conflict_table is not None else ({}, {})
    nbrs = cache.nbrs
    collapse = horizon + 1
    # Heap entries: (f, conflicts, -t, v, parent state key); key = min(t, collapse) * size + v.
    heap = [(dist[start], 0, 0, start, -1)]
    parent: dict[int, int] = {}
    pops = 0
    while heap:
        _, conf, neg_t, v, pkey = heapq.heappop(heap)
        t = -neg_t
        key = (t if t < collapse else collapse) * size + v
        if key in parent:
            continue
        parent[key] = pkey
        if v == goal and t >= goal_free_from:
            path = []
            while key >= 0:
                path.append(key % size)
                key = parent[key]
            path.reverse()
            return path
        pops += 1
        if budget is not None and not pops & 1023:
            budget.check()
        tn = t + 1
        kt = (tn if tn < collapse else collapse) * size
        for n in nbrs[v] + (v,):
            if kt + n in parent or dist[n] >= INF:
                continue
            nk = tn * size + n
            if nk in vertex:
                continue
            if (tn * size + v) * size + n in edge:
                continue
            p = parked.get(n)
            if p is not None and tn >= p:
                continue
            cn = conf
            if occ:
                cn += occ.get(nk, 0)
            if rest:
                r = rest.get(n)
                if r is not None and tn >= r:
                    cn += 1
            heapq.heappush(heap, (tn + dist[n], cn, -tn, n, key))
    return None


def joint_space_time_astar(
    cache: DistanceCache,
    starts: list[int],
    goals: list[int],
    constraints: list[Constraints],
    budget=None,
) -> list[list[int]] | None:
    """Jointly optimal (sum of costs) conflict-free paths of a small group, or None.

    A* over ``(t, joint state)`` with operator decomposition (one agent's move
    per intermediate node).  Member ``k`` obeys ``constraints[k]``; members
    never share a cell or swap.  A member's state is its cell or -1, "resting on
    its goal for good" (free, never left, allowed only once no constraint
    touches its goal any more), so the cost is the standard sum of costs.
    Past the last constrained timestep the problem is static and states are
    merged across time, so the search space is finite.
    """
    k = len(starts)
    size = cache.size
    nbrs = cache.nbrs
    dists = [cache.dist(g) for g in goals]
    if any(d[s] >= INF for d, s in zip(dists, starts)) or any(c.parked for c in constraints):
        return None
    vertex = [{t * size + v for v, t in c.vertex} for c in constraints]
    edge = [{(t * size + u) * size + v for u, v, t in c.edge} for c in constraints]
    free_from = [max((t for v, t in c.vertex if v == g), default=-1) + 1 for c, g in zip(constraints, goals)]
    horizon = max([t for c in constraints for _, t in c.vertex] + [t for c in constraints for _, _, t in c.edge] + [0])
    collapse = horizon + 1
    start = tuple(starts)
    h0 = sum(d[s] for d, s in zip(dists, start))
    tick = 0
    # (f, h, tick, g, t, state, od, parent key); od = None or (member, partial move tuple)
    heap: list[tuple] = [(h0, h0, 0, 0, 0, start, None, None)]
    closed: dict[tuple, tuple | None] = {}
    partial: tuple[int, ...]  # the moves chosen so far of the joint move being expanded
    pops = 0
    while heap:
        _, h, _, g, t, state, od, pkey = heapq.heappop(heap)
        pops += 1
        if budget is not None and not pops & 1023:
            budget.check()
        if od is None:
            key = (t if t < collapse else collapse, state)
            if key in closed:
                continue
            closed[key] = pkey
            if all(s < 0 for s in state):
                seq = []
                while key is not None:
                    seq.append(key[1])
                    key = closed[key]
                seq.reverse()
                return [[st[j] for st in seq[: next(i for i, st in enumerate(seq) if st[j] < 0)]] for j in range(k)]
            j, partial, base = 0, (), key
        else:
            j, partial = od
            base = pkey
        tn = t + 1
        s = state[j]
        goal = goals[j]
        dist = dists[j]
        if s < 0:
            options: tuple = (-1,)
        else:
            options = nbrs[s] + (s,) + ((-1,) if s == goal and free_from[j] <= tn else ())
        here = s if s >= 0 else goal
        hk = dist[here]
        last = j + 1 == k
        for o in options:
            cell = o if o >= 0 else goal
            if dist[cell] >= INF:
                continue
            if o >= 0 and (tn * size + cell in vertex[j] or (tn * size + here) * size + cell in edge[j]):
                continue
            clash = False
            for i, pi in enumerate(partial):
                ci = pi if pi >= 0 else goals[i]
                if ci == cell:
                    clash = True
                    break
                if cell != here:
                    si = state[i]
                    if (si if si >= 0 else goals[i]) == cell and ci == here:
                        clash = True
                        break
            if clash:
                continue
            gn = g + (1 if o >= 0 else 0)
            hn = h - hk + (dist[cell] if o >= 0 else 0)
            tick += 1
            if last:
                new = partial + (o,)
                if (tn if tn < collapse else collapse, new) in closed:
                    continue
                heapq.heappush(heap, (gn + hn, hn, tick, gn, tn, new, None, base))
            else:
                heapq.heappush(heap, (gn + hn, hn, tick, gn, t, state, (j + 1, partial + (o,)), base))
    return None
