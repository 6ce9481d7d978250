"""Expert demonstrations: ODrM* plans on worlds from the training distribution, stored compactly.

A demonstration is a world plus the expert's joint path and the agents'
goals (the path's last cells, except for a windowed plan that stops short of
them); observations are rebuilt from it when training, so a shard of
thousands of demonstrations is a few megabytes.  Shards are ``.npz`` files of
plain arrays (no pickle).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..files import write_atomic
from ..instances import TrainingDistribution
from ..plans import pad_paths


@dataclass
class Demo:
    grid: np.ndarray  # bool [y, x]
    paths: np.ndarray  # int (T + 1, n, 2): joint positions, step 0 = starts
    goal_cells: np.ndarray | None = None  # int (n, 2); None: the last positions (a plan that ends on the goals)

    @property
    def goals(self) -> np.ndarray:
        return self.paths[-1] if self.goal_cells is None else self.goal_cells

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(grid, paths, goals): what crosses a process boundary; ``Demo(*arrays)`` rebuilds it."""
        return self.grid, self.paths, np.asarray(self.goals)

    def actions(self) -> np.ndarray:
        """int (T, n): the expert's action at each step."""
        from ..grid import DELTAS

        delta = self.paths[1:] - self.paths[:-1]
        # Map each (dx, dy) to its action id through a 3x3 lookup.
        lut = np.zeros((3, 3), dtype=np.int64)
        for a, (dx, dy) in enumerate(DELTAS):
            lut[dx + 1, dy + 1] = a
        return lut[delta[..., 0] + 1, delta[..., 1] + 1]


def expert_demo(
    rng: np.random.Generator,
    dist: TrainingDistribution,
    epsilon: float,
    time_limit: float,
    max_steps: int,
    prefix_policy=None,
    prefix_steps: int = 0,
    expert: str = "odrm",
    shield_patience: int | None = None,
    lifelong: bool = False,
) -> Demo | None:
    """One demonstration on a fresh world, or None when the expert gave up (timeout, no solution, too long).

    With ``prefix_policy`` (a :class:`~primal.policy.rollout.PolicyRunner`),
    the policy first acts alone for ``prefix_steps`` steps (through the
    collision shield with ``shield_patience``, if given) and the expert
    plans from where it left the agents (DAgger-style: the expert is shown
    the states the policy itself gets into, not only its own).  With
    ``lifelong`` that prefix is a lifelong run (:mod:`primal.lifelong`:
    drawn goals, the next one on each arrival) and the expert plans to the
    goals the agents hold at its end (made distinct, as a complete planner
    needs).  ``expert``
    is odrm (ODrM* inflated by ``epsilon``), lacam (without rotations,
    which the gridworld cannot execute) or lns (the lifelong planners'
    windowed MAPF-LNS: the team's next :data:`~primal.planners.window_lns.DEFAULT_HORIZON`
    steps, improved for ``time_limit`` seconds; goals as they are, shared ones included).
    """
    from ..planners import lacam, odrm, window_lns

    inst = dist.sample(rng)
    starts, goals = inst.starts, inst.goals
    if prefix_policy is not None and prefix_steps > 0 and lifelong:
        from ..lifelong.policy import PolicyPlanner
        from ..lifelong.run import distinct_goals, run_lifelong
        from ..lifelong.tasks import DrawnGoals

        seed = int(rng.integers(1 << 31))
        life = run_lifelong(
            inst.grid,
            inst.starts,
            DrawnGoals(inst.grid, inst.starts, seed),
            prefix_steps,
            lambda first: PolicyPlanner(prefix_policy, inst.grid, first, shield_patience, seed),
            seed=seed,
        )
        starts = [p[-1] for p in life.paths]
        goals = life.goals if expert == "lns" else distinct_goals(inst.grid, starts, life.goals)
    elif prefix_policy is not None and prefix_steps > 0:
        from ..policy.rollout import run_episode

        run = run_episode(
            prefix_policy,
            inst.grid,
            inst.starts,
            inst.goals,
            prefix_steps,
            seed=int(rng.integers(1 << 31)),
            shield_patience=shield_patience,
        )
        starts = [p[-1] for p in run.paths]
    if expert == "lns":
        window = window_lns.plan(inst.grid, starts, goals, time_limit=time_limit, seed=int(rng.integers(1 << 31)))
        paths = np.array(window.configs, dtype=np.int64)
        if (paths[1:] == paths[:-1]).all():
            return None  # every agent on its goal: nothing to learn
        return Demo(inst.grid, paths, np.array(goals, dtype=np.int64))
    if expert == "lacam":
        result = lacam.plan(
            inst.grid, starts, goals, time_limit=time_limit, seed=int(rng.integers(1 << 31)), rotations=False
        )
    else:
        result = odrm.plan(inst.grid, starts, goals, epsilon=epsilon, time_limit=time_limit)
    if not result.solved:
        return None
    paths = np.array(pad_paths(result.paths), dtype=np.int64).transpose(1, 0, 2)
    if len(paths) - 1 > max_steps or len(paths) < 2:
        return None
    return Demo(inst.grid, paths)


def save_shard(path: str | os.PathLike, demos: list[Demo]) -> None:
    with write_atomic(path) as tmp:
        np.savez_compressed(
            tmp,
            sizes=np.array([d.grid.shape[0] for d in demos], dtype=np.int32),
            widths=np.array([d.grid.shape[1] for d in demos], dtype=np.int32),
            agents=np.array([d.paths.shape[1] for d in demos], dtype=np.int32),
            lengths=np.array([d.paths.shape[0] for d in demos], dtype=np.int32),
            grids=np.concatenate([d.grid.ravel() for d in demos]),
            paths=np.concatenate([d.paths.ravel() for d in demos]).astype(np.int16),
            goals=np.concatenate([np.asarray(d.goals).ravel() for d in demos]).astype(np.int16),
        )


def load_shard(path: str | os.PathLike) -> list[Demo]:
    with np.load(path, allow_pickle=False) as f:
        sizes, widths, agents, lengths = f["sizes"], f["widths"], f["agents"], f["lengths"]
        grids, paths = f["grids"], f["paths"].astype(np.int64)
        goals = f["goals"].astype(np.int64) if "goals" in f else None  # shards before windowed experts: none
    out, gi, pi, ai = [], 0, 0, 0
    for h, w, n, t in zip(sizes, widths, agents, lengths):
        grid = grids[gi : gi + h * w].reshape(h, w)
        p = paths[pi : pi + t * n * 2].reshape(t, n, 2)
        g = None if goals is None else goals[ai : ai + n * 2].reshape(n, 2)
        gi += h * w
        pi += t * n * 2
        ai += n * 2
        out.append(Demo(grid.astype(bool), p, g))
    return out


def load_demo_dirs(dirs: list[str]) -> list[Demo]:
    demos: list[Demo] = []
    for d in dirs:
        for shard in sorted(Path(d).glob("*.npz")):
            demos.extend(load_shard(shard))
    return demos


def _latest_policy(path: str | None, loaded: tuple):
    """(mtime, runner) for the model file at ``path``, reloaded when the file changed."""
    if path is None or not os.path.exists(path):
        return loaded
    mtime = os.path.getmtime(path)
    if loaded and loaded[0] == mtime:
        return loaded
    from ..policy.rollout import PolicyRunner

    try:
        return (mtime, PolicyRunner.from_file(path, mode="sample", seed=int(mtime)))
    except ValueError:  # a file being replaced right now: keep the previous policy
        return loaded


def next_demo(
    rng: np.random.Generator,
    dist: TrainingDistribution,
    epsilon: float,
    time_limit: float,
    max_steps: int,
    dagger: tuple,
    loaded: tuple = (),
) -> tuple[Demo | None, tuple]:
    """One draw of the demonstration generators: a DAgger prefix of the latest policy or none (``dagger``:
    policy path, probability, longest prefix, expert, shield patience, lifelong share), then
    :func:`expert_demo`; returns the demonstration (None if the expert gave up) and the policy now loaded."""
    policy_path, dagger_probability, dagger_max_prefix, expert, shield_patience, lifelong_share = dagger
    prefix_policy, prefix = None, 0
    if dagger_probability > 0 and rng.random() < dagger_probability:
        loaded = _latest_policy(policy_path, loaded)
        if loaded:
            prefix_policy, prefix = loaded[1], int(rng.integers(1, dagger_max_prefix + 1))
    lifelong = prefix > 0 and rng.random() < lifelong_share
    demo = expert_demo(
        rng, dist, epsilon, time_limit, max_steps, prefix_policy, prefix, expert, shield_patience, lifelong
    )
    return demo, loaded


def _worker(
    queue,
    out_dir: str | None,
    seed: int,
    dist: TrainingDistribution,
    epsilon: float,
    time_limit: float,
    max_steps: int,
    shard_size: int,
    dagger: tuple,
):
    import torch

    torch.set_num_threads(1)
    rng = np.random.default_rng(seed)
    loaded: tuple = ()
    pending: list[Demo] = []
    shard_index = 0
    while True:
        demo, loaded = next_demo(rng, dist, epsilon, time_limit, max_steps, dagger, loaded)
        if demo is None:
            continue
        queue.put(demo.arrays())
        if out_dir is not None:
            pending.append(demo)
            if len(pending) >= shard_size:
                save_shard(Path(out_dir) / f"demos-s{seed}-{shard_index:05d}-{int(time.time())}.npz", pending)
                pending, shard_index = [], shard_index + 1


class DemoStream:
    """Background processes generating fresh demonstrations, optionally saving them as shards."""

    def __init__(
        self,
        workers: int,
        seed: int,
        dist: TrainingDistribution,
        epsilon: float,
        time_limit: float,
        max_steps: int,
        out_dir: str | None = None,
        shard_size: int = 200,
        dagger: tuple = (None, 0.0, 0, "odrm", None, 0.0),
    ):
        ctx = mp.get_context("spawn")
        self.queue = ctx.Queue(maxsize=256)
        if out_dir is not None:
            Path(out_dir).mkdir(parents=True, exist_ok=True)
        self.procs = [
            ctx.Process(
                target=_worker,
                args=(self.queue, out_dir, seed * 1000 + k, dist, epsilon, time_limit, max_steps, shard_size, dagger),
                daemon=True,
            )
            for k in range(workers)
        ]
        for p in self.procs:
            p.start()

    def get(self, timeout: float = 0.0) -> Demo | None:
        """The next fresh demonstration, waiting up to ``timeout`` seconds; None if none came."""
        import queue

        try:
            arrays = self.queue.get(timeout=timeout) if timeout > 0 else self.queue.get_nowait()
        except queue.Empty:
            return None
        return Demo(*arrays)

    def close(self) -> None:
        for p in self.procs:
            p.terminate()
        for p in self.procs:
            p.join(timeout=5)
