"""PIBT: one joint step of many agents by priority inheritance with backtracking.

After Okumura, Machida, Defago & Tamura, "Priority inheritance with
backtracking for iterative multi-agent path finding" (AIJ 2022), used here as
LaCAM's configuration generator (Okumura, AAAI 2023), with the swap technique
of LaCAM* (Okumura, IJCAI 2023).

One call of :meth:`PIBT.step` maps a configuration (one flat cell per agent)
to the next.  Agents decide in priority order; an agent ranks its own cell and
its neighbours by true distance to its goal and takes the best cell nobody has
reserved.  If that cell holds an agent that has not decided yet, that agent
inherits the priority and must move away first (it may not take the cell of
the agent that pushed it); if it cannot, the pusher backtracks to its next
cell.  The result never has two agents on one cell nor two agents swapping
cells; an agent may follow another into the cell it leaves.

Rotations (a cycle of agents each moving into the next one's cell) are legal
in standard MAPF but cannot happen in PRIMAL's gridworld, which executes moves
one at a time; ``rotations=False`` excludes them, so that every step can be
executed there in a leader-first order.

Swap technique (LaCAM*): PIBT alone cannot let two agents that must pass each
other in a corridor do so: the pusher keeps pushing the other back.  When the
best cell of agent ``i`` holds an agent ``j`` that has to get past ``i``
(found by walking the corridor ahead), and there is a branching cell behind
``i``, ``i`` ranks its cells in reverse (it backs away) and pulls ``j`` into
the cell it leaves, until both reach the branch and can pass.  A caller may
bar agents from backing away for a step (:attr:`PIBT.no_swap`); the agents
whose frame backed away are listed in :attr:`PIBT.backed_off`.

Distances come from the map's :class:`~primal.planners.astar.DistanceTables`:
the same true distances as :meth:`DistanceCache.dist`, but computed for all
goals at once by a numpy breadth-first search and stored compactly (one entry
per free cell, ``slot[v]`` that of flat cell ``v``), since hundreds of agents
on a 160x160 map would otherwise cost seconds of Python BFS and hundreds of MB
of lists.
"""

from __future__ import annotations

import random
from collections.abc import Sequence

from .astar import DistanceCache


def distance_views(cache: DistanceCache, goals: Sequence[int], budget=None) -> list[memoryview]:
    """The distance table of each flat goal cell (:meth:`DistanceTables.tables`), indexed by slot, as a
    memoryview: read one entry at a time from Python it gives plain ints, several times faster than numpy."""
    return [t.data for t in cache.tables.tables(goals, budget)]


class PIBT:
    """The configuration generator for one instance: graph, goals and distance tables.

    ``dists[i]`` is agent ``i``'s table indexed by slot (:func:`distance_views`; by default those of the
    map's store); a caller that fetches them step by step may assign :attr:`dists` before each step.
    ``seed`` drives the random tie-breaking; ``swap`` enables the swap
    technique; ``rotations=False`` forbids cyclic moves (see the module text); ``make_way``: an agent pushed
    by another breaks ties between its cells farthest from the pusher's goal first (off its way: the
    collision shield's rule).
    """

    def __init__(
        self,
        cache: DistanceCache,
        goals: Sequence[int],
        dists: Sequence[Sequence[int]] | None = None,
        seed: int = 0,
        swap: bool = True,
        rotations: bool = True,
        make_way: bool = False,
    ):
        self.nbrs = cache.nbrs
        self.size = cache.size
        self.slot = cache.tables.slot_list
        self.goals = list(goals)
        self.n = len(self.goals)
        self.dists = list(dists) if dists is not None else distance_views(cache, self.goals)
        self.rng = random.Random(seed)
        self.swap = swap
        self.rotations = rotations
        self.make_way = make_way
        # A dead end holding an agent on its own goal is ignored when walking
        # corridors for the swap technique: that agent need not move.
        self.dead_end = cache.dead_ends
        self._occ_now: list[int] = []
        self._occ_next: list[int] = []
        self._next: list[int] = []
        self._config: Sequence[int] = ()
        # Per agent, the cells it ranks itself for the next step (best first), or None to rank by
        # true distance; set before each step by a caller with preferences of its own (the shield).
        self.preferences: Sequence[Sequence[int] | None] | None = None
        # Agents that may not back away by the swap technique this step (set by a caller that remembers who
        # backed away lately), and those whose frame backed away in the last step.
        self.no_swap: set[int] = set()
        self.backed_off: list[int] = []

    # -- one joint step ------------------------------------------------------

    def step(
        self, config: Sequence[int], order: Sequence[int], constraints: Sequence[tuple[int, int]] = ()
    ) -> list[int] | None:
        """The next configuration from ``config``, or None when none obeys the constraints.

        ``order`` lists the agents by decreasing priority; ``constraints`` are
        ``(agent, cell)`` pairs fixing some agents' next cells (each a
        neighbour of, or equal to, the agent's cell), as LaCAM's low level
        asks.  None when the constraints conflict among themselves or an agent
        deciding at top level finds no cell.
        """
        size = self.size
        occ_now = [-1] * size
        for i, v in enumerate(config):
            occ_now[v] = i
        occ_next = [-1] * size
        nxt = [-1] * self.n
        self._occ_now, self._occ_next, self._next, self._config = occ_now, occ_next, nxt, config
        self.backed_off = []
        for i, v in constraints:
            if occ_next[v] >= 0:
                return None
            j = occ_now[v]
            if j >= 0 and j != i and nxt[j] == config[i]:
                return None
            nxt[i] = v
            occ_next[v] = i
        goals = self.goals
        prefs = self.preferences
        for i in order:
            if nxt[i] < 0:
                v = config[i]
                # An agent resting on its goal that nobody displaced stays (PIBT's first choice).
                if v == goals[i] and occ_next[v] < 0 and (prefs is None or prefs[i] is None):
                    nxt[i] = v
                    occ_next[v] = i
                elif not self._decide(i):
                    return None
        if not self.rotations and constraints and has_rotation(config, nxt):
            return None
        return nxt

    def _ranked(self, i: int, v: int, pusher: int = -1) -> list[int]:
        """Agent ``i``'s candidate cells from ``v``: closer to its goal first, then staying, then
        farther, each class nearest first; among equals, with ``make_way`` and a ``pusher``, cells farther
        from the pusher's goal first, then cells nobody stands on, the rest in random order.  An agent with
        :attr:`preferences` of its own takes those instead, pushed and with ``make_way`` regrouped into the
        same classes, each cell farther from the pusher's goal first (its own order breaking ties)."""
        own = self.preferences[i] if self.preferences is not None else None
        d, slot = self.dists[i], self.slot
        if own is not None:
            if pusher < 0 or not self.make_way:
                return list(own)
            dv, dp = d[slot[v]], self.dists[pusher]
            return sorted(own, key=lambda u: (0 if d[slot[u]] < dv else (1 if u == v else 2), -dp[slot[u]]))
        dv = d[slot[v]]
        nb = self.nbrs[v]
        closer = [u for u in nb if d[slot[u]] < dv]
        farther = [u for u in nb if d[slot[u]] >= dv]
        # Nearest first: on weighted tables (congestion guidance) neighbours differ by more than one step.  On
        # true distances every neighbour of a class is as far, and the stable sort keeps the tie-break.
        if len(closer) > 1:
            self._tie_break(closer, pusher)
            closer.sort(key=lambda u: d[slot[u]])
        closer.append(v)
        if farther:
            if len(farther) > 1:
                self._tie_break(farther, pusher)
                farther.sort(key=lambda u: d[slot[u]])
            closer.extend(farther)
        return closer

    def _tie_break(self, cells: list[int], pusher: int = -1) -> None:
        occ = self._occ_now
        if pusher >= 0 and self.make_way:
            # Out of the pusher's way first: a cell nearer its goal is where it will push again next step.
            dp, slot, rnd = self.dists[pusher], self.slot, self.rng.random
            cells.sort(key=lambda u: (-dp[slot[u]], occ[u] >= 0, rnd()))
        elif len(cells) == 2:
            a, b = cells
            ta, tb = occ[a] >= 0, occ[b] >= 0
            if ta > tb or (ta == tb and self.rng.random() < 0.5):
                cells[0], cells[1] = b, a
        else:
            rnd = self.rng.random
            cells.sort(key=lambda u: (occ[u] >= 0, rnd()))

    def _decide(self, root: int) -> bool:
        """PIBT(root) with an explicit stack (an inheritance chain may be as long as the team)."""
        occ_now, occ_next, nxt, config = self._occ_now, self._occ_next, self._next, self._config
        check_cycles = not self.rotations
        # Frame: [agent, ranked cells, next index, swap partner or -1]
        stack = [self._frame(root, -1)]
        outcome = None  # result of the frame just popped, for the one below
        while stack:
            frame = stack[-1]
            i, cells, k, partner = frame
            vi = config[i]
            if outcome is None or outcome is False:
                outcome = None
                while k < len(cells):
                    u = cells[k]
                    k += 1
                    if occ_next[u] >= 0:
                        continue
                    j = occ_now[u]
                    if j >= 0 and j != i:
                        if nxt[j] == vi:  # would swap with j
                            continue
                        if nxt[j] >= 0 and check_cycles and _closes_cycle(j, vi, nxt, occ_now, config):
                            continue
                    occ_next[u] = i
                    nxt[i] = u
                    if j < 0 or j == i or nxt[j] >= 0:
                        outcome = True
                        break
                    frame[2] = k
                    stack.append(self._frame(j, i))
                    break
                else:
                    # No cell: stay (the pusher, whose reservation this overwrites, backtracks).
                    occ_next[vi] = i
                    nxt[i] = vi
                    stack.pop()
                    outcome = False
                    continue
                if outcome is None:
                    continue  # a pushed agent decides first
            # Agent i holds cells[k - 1].
            if (
                partner >= 0
                and k == 1
                and nxt[partner] < 0
                and occ_next[vi] < 0
                and not (check_cycles and _closes_cycle(i, config[partner], nxt, occ_now, config))
            ):
                nxt[partner] = vi
                occ_next[vi] = partner
            stack.pop()
            outcome = True
        return bool(outcome)

    def _frame(self, i: int, pusher: int) -> list:
        v = self._config[i]
        cells = self._ranked(i, v, pusher)
        partner = -1
        if self.swap and cells[0] != v and i not in self.no_swap:
            partner = self._swap_partner(i, v, cells[0])
            if partner >= 0:
                cells.reverse()
                self.backed_off.append(i)
        return [i, cells, 0, partner]

    # -- swap technique ------------------------------------------------------

    def _swap_partner(self, i: int, v: int, best: int) -> int:
        """The agent ``i`` must let pass by backing off (see the module text), or -1."""
        occ_now, nxt = self._occ_now, self._next
        j = occ_now[best]
        if j >= 0 and nxt[j] < 0 and self._must_pass(i, j, v, best) and self._room_behind(best, v):
            return j
        for u in self.nbrs[v]:
            k = occ_now[u]
            if k < 0 or u == best:
                continue
            if self._must_pass(k, i, v, best) and self._room_behind(best, v):
                return k
        return -1

    def _exits(self, cell: int, came_from: int) -> tuple[int, int]:
        """Number of ways on from ``cell`` other than back to ``came_from``, and one of them."""
        occ, goals, dead_end = self._occ_now, self.goals, self.dead_end
        count, last = 0, -1
        for u in self.nbrs[cell]:
            if u == came_from:
                continue
            a = occ[u]
            if dead_end[u] and a >= 0 and goals[a] == u:
                continue
            count += 1
            last = u
        return count, last

    def _must_pass(self, pusher: int, puller: int, at: int, ahead: int) -> bool:
        """Whether ``pusher`` (on ``at``, heading for ``ahead`` where ``puller`` is) and ``puller``
        must pass each other: pushing ``puller`` down the corridor while that brings ``pusher``
        closer reaches no side branch, and ``puller`` wants to go the other way."""
        dp, slot = self.dists[pusher], self.slot
        back, front = at, ahead
        while dp[slot[front]] < dp[slot[back]]:
            count, way = self._exits(front, back)
            if count >= 2:
                return False  # puller can step aside here
            if count == 0:
                break
            back, front = front, way
        dq = self.dists[puller]
        b, f = slot[back], slot[front]
        return dq[b] < dq[f] and (dp[b] == 0 or dp[f] < dp[b])

    def _room_behind(self, ahead: int, at: int) -> bool:
        """Whether backing off from ``at`` (away from ``ahead``) reaches a branching cell."""
        back, front = ahead, at
        while front != ahead:
            count, way = self._exits(front, back)
            if count >= 2:
                return True
            if count == 0:
                return False
            back, front = front, way
        return False


def _closes_cycle(j: int, cell: int, nxt: Sequence[int], occ_now: Sequence[int], config: Sequence[int]) -> bool:
    """Whether following the decided moves from agent ``j`` leads into ``cell``."""
    seen = 0
    while j >= 0 and nxt[j] >= 0 and nxt[j] != config[j]:
        w = nxt[j]
        if w == cell:
            return True
        j = occ_now[w]
        seen += 1
        if seen > len(nxt):
            return True  # already a cycle elsewhere; refuse to extend it
    return False


def leader_first_order(before: Sequence, after: Sequence) -> list[int] | None:
    """An order of the agents of the joint move ``before -> after`` (cells, one per agent) in
    which every agent entering an occupied cell comes after the agent leaving it, as PRIMAL's
    gridworld needs to execute it; None when agents rotate (no such order exists)."""
    at = {c: i for i, c in enumerate(before)}
    leader = [at.get(b, -1) if b != a else -1 for a, b in zip(before, after)]
    state = [0] * len(before)  # 0 unplaced, 1 on the current chain, 2 placed
    order: list[int] = []
    for s in range(len(before)):
        chain = []
        a = s
        while a >= 0 and state[a] == 0:
            state[a] = 1
            chain.append(a)
            a = leader[a]
        if a >= 0 and state[a] == 1:
            return None
        for b in reversed(chain):
            state[b] = 2
            order.append(b)
    return order


def has_rotation(before: Sequence, after: Sequence) -> bool:
    """Whether the joint move ``before -> after`` has a cycle of agents each entering the next one's cell."""
    return leader_first_order(before, after) is None
