"""Running the learned policy: batched decisions with per-agent LSTM state, and test-mode episodes.

:class:`PolicyRunner` is what every consumer of the policy calls (``primal
solve``, evaluation, the planner nodes, the fleet planner): observation in,
action and probabilities out, each agent's recurrent state kept by id.
"""

from __future__ import annotations

import time
import zlib
from collections.abc import Hashable, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from ..grid import EAST, NORTH, SOUTH, STAY, WEST, Actions, Cell
from ..instances import paper_step_cap  # noqa: F401  (part of this module's interface)
from ..observation import AGENTS, OBSTACLES, OTHER_GOALS, ObservationBuilder
from ..shield import StepShield
from ..world import GridWorld, StepResult
from .decision_rule import DECISION_MODES, DecisionRule  # noqa: F401 (DECISION_MODES: the planner nodes import it here)
from .model_io import load_model
from .network import PrimalNet

# From this many agents per call on, the convolutions run in oneDNN's blocked layout
# (PrimalNet.conv_blocked): same numbers, the forward about 2x faster at batch 1024;
# at batch 1 the extra conversions cost more than they save (decide: 0.73 ms plain,
# 1.03 ms blocked; batch 2: 1.34 and 1.22 ms).
BLOCKED_MIN_BATCH = 2


def _splitmix64(x: np.ndarray) -> np.ndarray:
    """A counter-based generator: uniform [0, 1) floats that depend only on ``x`` (uint64)."""
    with np.errstate(over="ignore"):
        z = x + np.uint64(0x9E3779B97F4A7C15)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        z = z ^ (z >> np.uint64(31))
    return (z >> np.uint64(11)).astype(np.float64) / float(1 << 53)


def passage_cuts(maps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each view ((n, C, fov, fov)): whether the agent at its centre holds the one passage, through the
    static obstacles in view, between an agent off its goal and a goal no agent stands on (the goals in view
    are those of the agents in view); and, where it does, its moves (bool (n, 5)) that lead away from every
    agent off its goal.
    """
    n, _, fov, _ = maps.shape
    half = fov // 2
    cut, away = np.zeros(n, dtype=bool), np.zeros((n, 5), dtype=bool)
    free = maps[:, OBSTACLES] == 0
    # the ring of 8 cells round the agent, north first, clockwise; its free moves are the even entries
    ring = free[
        :,
        [half + 1, half + 1, half, half - 1, half - 1, half - 1, half, half + 1],
        [half, half + 1, half + 1, half + 1, half, half - 1, half - 1, half - 1],
    ]
    moves = ring[:, ::2]
    linked = moves & np.roll(moves, -1, axis=1) & ring[:, 1::2]  # a move's cell joined to the next one's round the ring
    # where the free moves are all joined round the ring, the agent's cell is no passage
    rows = np.flatnonzero(moves.sum(axis=1) - linked.sum(axis=1) > 1)
    if len(rows) == 0:
        return cut, away
    free, m = free[rows], maps[rows]
    free[:, half, half] = False
    waiting = (m[:, AGENTS] > 0) & (m[:, OTHER_GOALS] == 0)
    open_goal = (m[:, OTHER_GOALS] > 0) & (m[:, AGENTS] == 0)
    # label the free space without the agent's cell: each cell takes the largest label among its free neighbours
    labels = np.where(free, np.arange(1, fov * fov + 1, dtype=np.int16).reshape(fov, fov), np.int16(0))
    while True:
        grown = labels.copy()
        np.maximum(grown[:, 1:], labels[:, :-1], out=grown[:, 1:])
        np.maximum(grown[:, :-1], labels[:, 1:], out=grown[:, :-1])
        np.maximum(grown[:, :, 1:], labels[:, :, :-1], out=grown[:, :, 1:])
        np.maximum(grown[:, :, :-1], labels[:, :, 1:], out=grown[:, :, :-1])
        grown *= free
        if np.array_equal(grown, labels):
            break
        labels = grown
    side = np.zeros(
        (len(rows), 5), dtype=labels.dtype
    )  # the region each move enters (0: none); rows grow north (DELTAS)
    side[:, NORTH], side[:, EAST] = labels[:, half + 1, half], labels[:, half, half + 1]
    side[:, SOUTH], side[:, WEST] = labels[:, half - 1, half], labels[:, half, half - 1]
    flat, k = labels.reshape(len(rows), 1, -1), len(rows)
    has_waiting = ((flat == side[:, :, None]) & waiting.reshape(k, 1, -1)).any(axis=2) & (side > 0)
    has_goal = ((flat == side[:, :, None]) & open_goal.reshape(k, 1, -1)).any(axis=2) & (side > 0)
    apart = side[:, :, None] != side[:, None, :]
    cut[rows] = (has_waiting[:, :, None] & has_goal[:, None, :] & apart).any(axis=(1, 2))
    away[rows] = (side > 0) & ~has_waiting
    return cut, away


class PolicyRunner:
    """A loaded network plus the recurrent state of every agent it decides for, deciding by a :class:`DecisionRule`.

    ``rule.mode`` "greedy" takes the most likely action (the paper's test rule);
    "sample" draws from the policy's distribution, sharpened by ``temperature``
    below 1 (probabilities raised to ``1 / temperature``): a full-temperature
    draw is a random walk that drifts to the goal too slowly across big
    worlds, the argmax deadlocks in crowds.  So an agent whose view is clear of
    obstacles (nothing outside the world in it either), out on open floor,
    draws at ``temperature_clear`` instead (None: ``temperature``); where
    obstacles are in view, the full draw is what gets agents out of dead ends.
    An agent on its own goal draws at ``temperature_goal`` (None: the
    temperature its view gives): success needs every agent on its goal at
    once, and a full draw on goal steps off it now and then, however crowded
    the team.  With ``goal_radius`` R (None: no limit) that temperature holds
    only while no agent within R steps (Manhattan) of it is off its own goal
    as far as the view shows (an agent in a cell that is not a goal of anyone
    in view): an agent on its goal still steps aside for one passing by, but
    not among agents as settled as itself.
    An agent on its goal whose blocking head gives more than ``yield_blocking``
    (None: off) gives way: it does not stay while it has another valid move.
    The net learned to tell when it blocks another agent's way (the paper's
    blocking label) but, trained mostly on the expert's demonstrations, rarely
    steps aside of itself in a 1-wide passage; giving way helps small teams
    and hurts crowds (README).  With ``yield_passage`` an agent on its goal
    also gives way where it holds the one passage, through the static
    obstacles in its view, between an agent off its goal and a free goal
    (:func:`passage_cuts`), and steps aside rather than towards the agents
    waiting where it can: the blocking head rarely fires in 1-wide passages
    (README).

    The rule is ``rule`` if given, else the one ``meta`` (the model's
    metadata) was shipped with; ``mode`` and the keyword ``overrides`` (rule
    fields) replace its fields where they are not None.  ``blocked`` False
    keeps every batch on the plain convolution path (the reference the tests
    compare with).
    """

    def __init__(
        self,
        net: PrimalNet,
        meta: dict | None = None,
        mode: str | None = None,
        seed: int | None = None,
        *,
        rule: DecisionRule | None = None,
        blocked: bool | None = None,
        **overrides,
    ):
        changes = {name: value for name, value in dict(overrides, mode=mode).items() if value is not None}
        self.rule = (rule or DecisionRule.from_meta(meta)).replace(**changes).validate(net.config.fov)
        half = net.config.fov // 2  # the agent sits at view cell (half, half)
        steps = np.add.outer(*(2 * [np.abs(np.arange(net.config.fov) - half)]))
        self._near = (steps > 0) & (steps <= (self.rule.goal_radius or 0))
        self.net = net.eval()
        self.meta = meta or {}
        self.seed = 0 if seed is None else int(seed)
        self.rng = np.random.default_rng(seed)
        self.distance_cap = self.meta.get("observation", {}).get("distance_cap")
        # None: the oneDNN path for batches of BLOCKED_MIN_BATCH or more, where torch has oneDNN.
        self.blocked = torch.backends.mkldnn.is_available() if blocked is None else blocked
        # Each agent's LSTM state: (h, c, i), row i of the batch its last call returned
        # (no per-agent tensors: 1024 agents a step made 2,048 views, 3 ms).
        self._state: dict[Hashable, tuple[torch.Tensor, torch.Tensor, int]] = {}
        self._last_call: tuple[list, torch.Tensor, torch.Tensor] | None = None  # its keys and new LSTM state
        self._key_hashes: tuple[list, np.ndarray] | None = None  # the last draws' keys and their hashes

    @classmethod
    def from_file(
        cls,
        path=None,
        mode: str | None = None,
        seed: int | None = None,
        *,
        rule: DecisionRule | None = None,
        shield: bool = False,
        **overrides,
    ) -> PolicyRunner:
        """Load a model file (None: the shipped one, the shield's with ``shield``); the rule (default: the
        model's) with ``mode`` and ``overrides`` changed where not None."""
        net, meta = load_model(path, shield)
        return cls(net, meta, mode, seed, rule=rule, **overrides)

    def observation_builder(self, grid: np.ndarray) -> ObservationBuilder:
        return ObservationBuilder(
            grid, fov=self.net.config.fov, distance_cap=self.distance_cap, path_channel=self.net.config.path_channel
        )

    def reset(self, keys: Sequence[Hashable] | None = None) -> None:
        """Forget the recurrent state of ``keys`` (all agents by default)."""
        if keys is None:
            self._state.clear()
        for k in keys or ():
            self._state.pop(k, None)

    def _gather(self, keys: Sequence[Hashable]) -> tuple[torch.Tensor, torch.Tensor]:
        """The LSTM state of ``keys``, zero for agents without one."""
        last = self._last_call
        if last is not None and last[0] == keys:
            # The same agents as the last call, in its order (a fleet's every step): its rows as they are, but
            # for the agents reset since.
            h, c = last[1], last[2]
            reset = [i for i, k in enumerate(keys) if k not in self._state]
            if reset:
                h, c = h.clone(), c.clone()
                h[reset], c[reset] = 0.0, 0.0
            return h, c
        h = torch.zeros(len(keys), self.net.config.lstm)
        c = torch.zeros_like(h)
        # Rows grouped by the call that returned them (usually one: the last step's), one copy per group.
        groups: dict[int, tuple[torch.Tensor, torch.Tensor, list[int], list[int]]] = {}
        for i, k in enumerate(keys):
            r = self._state.get(k)
            if r is not None:
                group = groups.setdefault(id(r[0]), (r[0], r[1], [], []))
                group[2].append(i)
                group[3].append(r[2])
        for source_h, source_c, into, rows in groups.values():
            at, src = torch.tensor(into), torch.tensor(rows)
            h[at], c[at] = source_h.index_select(0, src), source_c.index_select(0, src)
        return h, c

    def _draws(self, keys: Sequence[Hashable], step: int | None) -> np.ndarray:
        """Uniform draws in [0, 1) for sampling; keyed by (seed, agent, step) when ``step`` is given, so
        that one runner deciding for many agents and many runners deciding for one agent each agree."""
        if step is None:
            return self.rng.random(len(keys))
        if self._key_hashes is None or self._key_hashes[0] != keys:
            self._key_hashes = (list(keys), np.array([zlib.crc32(str(k).encode()) for k in keys], dtype=np.uint64))
        ids = self._key_hashes[1]
        return _splitmix64(ids * np.uint64(0x9E3779B97F4A7C15) ^ np.uint64((self.seed << 32) ^ int(step)))

    @torch.no_grad()
    def decide(
        self,
        keys: Sequence[Hashable],
        maps: np.ndarray,
        vectors: np.ndarray,
        step: int | None = None,
        valid: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Actions (int, (n,)) and probabilities ((n, 5)) for agents ``keys`` given their observations.

        Each agent's LSTM state is carried from its previous call.  ``step``
        makes sampled decisions reproducible per agent (see :meth:`_draws`).
        With the "valid" action filter, ``valid`` (bool (n, 5)) restricts the
        choice, and the probabilities returned are the renormalised ones used.
        """
        n, rule = len(keys), self.rule
        if n == 0:
            return np.zeros(0, dtype=np.int64), np.zeros((0, 5), dtype=np.float32)
        blocked = self.blocked and n >= BLOCKED_MIN_BATCH
        logits, _, blocking, (h, c) = self.net(
            torch.from_numpy(maps), torch.from_numpy(vectors), self._gather(keys), blocked=blocked
        )
        self._state.update(zip(keys, ((h, c, i) for i in range(n))))
        self._last_call = (list(keys), h, c)
        if rule.mode == "sample" and (
            rule.temperature != 1.0 or rule.clear != 1.0 or rule.temperature_goal is not None
        ):
            clear = ~maps[:, OBSTACLES].any(axis=(1, 2))
            temperature = np.where(clear, rule.clear, rule.temperature)
            if rule.temperature_goal is not None:
                settled = vectors[:, 2] == 0  # distance 0: on goal
                if rule.goal_radius is not None:
                    unsettled = (maps[:, AGENTS] > 0) & (maps[:, OTHER_GOALS] == 0)  # an agent off any goal in view
                    settled &= ~unsettled[:, self._near].any(axis=1)
                temperature = np.where(settled, rule.temperature_goal, temperature)
            logits = logits / torch.from_numpy(temperature.astype(np.float32))[:, None]
        probs = torch.softmax(logits, dim=1).numpy().astype(np.float32)
        if rule.action_filter == "valid" and valid is not None:
            probs = probs * valid
            probs /= probs.sum(axis=1, keepdims=True).clip(min=1e-12)
        on_goal = vectors[:, 2] == 0
        gives_way = np.zeros(n, dtype=bool)
        if rule.yield_blocking is not None:
            gives_way = on_goal & (torch.sigmoid(blocking).numpy() > rule.yield_blocking)
        if rule.yield_passage:
            rows = np.flatnonzero(on_goal & maps[:, AGENTS].any(axis=(1, 2)) & maps[:, OTHER_GOALS].any(axis=(1, 2)))
            cut, away = passage_cuts(maps[rows])
            rows, away = rows[cut], away[cut]
            gives_way[rows] = True
            # step aside rather than towards the agents waiting, where the view allows
            aside = probs[rows] * away
            better = aside.sum(axis=1) > 0
            probs[rows[better]] = aside[better] / aside[better].sum(axis=1, keepdims=True)
        if gives_way.any():
            moves = probs.sum(axis=1) - probs[:, STAY]
            gives_way &= moves > 0  # with no other move it stays
            probs[gives_way, STAY] = 0.0
            probs[gives_way] /= moves[gives_way, None]
        if rule.mode == "greedy":
            actions = probs.argmax(axis=1)
        else:
            cum = probs.cumsum(axis=1)
            draws = self._draws(keys, step)[:, None] * cum[:, -1:]
            actions = (draws > cum).sum(axis=1).clip(0, probs.shape[1] - 1)
        return actions.astype(np.int64), probs


def policy_actions(
    runner: PolicyRunner,
    builder: ObservationBuilder,
    world: GridWorld,
    keys: Sequence[Hashable],
    step: int,
    shield: StepShield | None = None,
) -> tuple[np.ndarray, Sequence[int] | None]:
    """The policy's actions for every agent of ``world`` now, and the order to execute them in: with
    ``shield``, its conflict-free joint move in leader-first order; without, None (the paper's random order)."""
    maps, vectors = builder.build(world.positions, world.goals)
    if shield is not None:
        # The shield moves agents into cells being vacated: no filter on occupied cells.
        chosen, probs = runner.decide(keys, maps, vectors, step=step)
        resolved = shield.resolve(world.positions, probs, chosen)
        assert resolved is not None, "no planned moves, so the shield always resolves"
        return resolved
    valid = world.valid_action_masks() if runner.rule.action_filter == "valid" else None
    actions, _ = runner.decide(keys, maps, vectors, step=step, valid=valid)
    return actions, None


@dataclass
class EpisodeResult:
    solved: bool
    steps: int
    paths: list[list[Cell]]
    runtime_s: float
    on_goal: int  # agents on their goal at the end


class Episode:
    """One test-mode episode: the world, the observation builder and the cells visited so far.

    :func:`run_episode` and :mod:`primal.rescue` both step through this:
    :meth:`policy_step` lets the policy decide for every agent,
    :meth:`execute` runs given actions (in a given order, if any).
    """

    def __init__(
        self,
        runner: PolicyRunner,
        grid: np.ndarray,
        starts: Sequence[Cell],
        goals: Sequence[Cell],
        seed: int | None = None,
        shield: StepShield | None = None,
    ):
        self.runner = runner
        self.world = GridWorld(grid, starts, goals, rng=np.random.default_rng(seed))
        # With a shield, the policy's distributions are resolved into one conflict-free joint move
        # (:mod:`primal.shield`) instead of the paper's rule (random order, a blocked move fails).
        self.shield = shield
        self.builder = runner.observation_builder(self.world.grid)
        self.keys = list(range(self.world.num_agents))
        runner.reset()
        self.paths = [[(int(p[0]), int(p[1]))] for p in self.world.positions]
        self.steps = 0
        self.solved = self.world.all_on_goal()

    def policy_step(self) -> StepResult:
        return self.execute(*policy_actions(self.runner, self.builder, self.world, self.keys, self.steps, self.shield))

    def execute(self, actions: Actions, order: Actions | None = None) -> StepResult:
        result = self.world.step(actions, order=order)
        if self.shield is not None:
            self.shield.advance(self.world.positions)
        self.steps += 1
        for i, p in enumerate(self.world.positions):
            self.paths[i].append((int(p[0]), int(p[1])))
        self.solved = result.done
        return result


def run_episode(
    runner: PolicyRunner,
    grid: np.ndarray,
    starts: Sequence[Cell],
    goals: Sequence[Cell],
    max_steps: int,
    seed: int | None = None,
    shield_patience: int | None = None,
) -> EpisodeResult:
    """Run the policy in the test-mode world until every agent is on its goal or ``max_steps``; with
    ``shield_patience`` (not None) each step goes through the collision shield (:mod:`primal.shield`)."""
    t0 = time.perf_counter()
    shield = None
    if shield_patience is not None:
        shield = StepShield(grid, goals, seed=0 if seed is None else seed, patience=shield_patience)
    episode = Episode(runner, grid, starts, goals, seed, shield)
    while not episode.solved and episode.steps < max_steps:
        episode.policy_step()
    on_goal = int(episode.world.on_goal().sum())
    return EpisodeResult(episode.solved, episode.steps, episode.paths, time.perf_counter() - t0, on_goal)
