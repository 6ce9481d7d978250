"""Ray workers: the evaluation study's runs, and training's demonstrations and RL rollouts, spread over
processes on this machine or over a cluster.

Ray is imported here only, and only when ``--workers`` asks for it: without
the flag everything runs as before (in one process; the demonstrations in the
config's ``demo_workers`` local processes).  A study's run depends on its
planner, its instance and its index alone (the planners draw from
``seed + k``), and demonstration i on the stream's seed and i alone (a
generator seeded with both), handed to the learner in index order: the
results, and the demonstrations the learner sees, are the same whatever the
worker count and whichever worker made what; only the timings differ (DAgger
prefixes excepted: they use whichever policy file is newest when drawn).  An
RL round's world k acts on a worker from a generator seeded with the round's
seed and k, with the weights the round started with (one process acts on with
the weights each update leaves).

    primal eval --workers 2 ...                         # a local Ray with 2 CPUs, started and stopped here
    primal train --workers 2 ...                        # the learner here, expert and rollouts on 2 Ray workers
    ray start --head --num-cpus 8                       # a cluster's head (each other node: ray start --address ...)
    primal eval --workers 16 --ray-address HEAD:6379 ...

Every node of a cluster needs this project installed (the same commit,
``scripts/setup.sh`` or ``pip install -e ros_ws/src/primal``) and the model
file at the same path (and, for DAgger, the run folder).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from .errors import InputError


def connect(workers: int, address: str | None = None) -> bool:
    """A Ray runtime for ``workers`` workers: the one this process is connected to already, the cluster at
    ``address`` (``ray start --head`` prints it), or a local one with ``workers`` CPUs.  Returns whether this
    call started it (so the caller shuts it down)."""
    import ray

    if ray.is_initialized():
        return False
    try:
        ray.init(
            address=address or None,
            num_cpus=None if address else workers,
            include_dashboard=False,
            log_to_driver=False,
            logging_level=logging.WARNING,
        )
    except ConnectionError as e:
        raise InputError("--ray-address", f"no Ray cluster at {address!r} ({e})") from None
    return True


class _EvalWorker:
    """One Ray actor: the study's planners, built once in its process, run on the instances it is sent."""

    def __init__(self, model: str | None, time_limits: dict[str, float], seed: int):
        import torch

        torch.set_num_threads(1)  # a worker per CPU: torch's own threads would fight the other workers
        self.model, self.time_limits, self.seed = model, time_limits, seed
        self.specs: dict = {}

    def run(self, planner: str, k: int, inst) -> dict:
        from .evaluate import PlannerSpec

        spec = self.specs.get(planner)
        if spec is None:
            spec = self.specs[planner] = PlannerSpec(planner, self.model, self.time_limits, self.seed)
        return spec.run(inst, k)


class EvalPool:
    """``workers`` Ray actors running the study's (planner, instance) runs, on the Ray runtime
    :func:`connect` gives; :meth:`run` yields the results in the instances' order, :meth:`close` stops the
    actors (and the local Ray it started)."""

    def __init__(self, workers: int, address: str | None, model: str | None, time_limits: dict[str, float], seed: int):
        import ray
        from ray.util import ActorPool

        self._started = connect(workers, address)
        actor = ray.remote(num_cpus=1)(_EvalWorker)
        self._actors: list = [actor.remote(model, time_limits, seed) for _ in range(workers)]
        self._pool = ActorPool(self._actors)

    def run(self, planner: str, instances: Sequence) -> Iterator[dict]:
        yield from self._pool.map(lambda a, job: a.run.remote(planner, *job), list(enumerate(instances)))

    def close(self) -> None:
        import ray

        for a in self._actors:
            ray.kill(a)
        if self._started:
            ray.shutdown()


class _TrainingWorker:
    """One Ray actor: the expert's demonstration i from a generator seeded with (seed, i), as many draws as
    the expert needs to produce one; and RL rollouts of one world each, acting with the weights sent."""

    def __init__(self, seed: int, dist, epsilon: float, time_limit: float, max_steps: int, dagger: tuple):
        import torch

        torch.set_num_threads(1)
        self.args = (dist, epsilon, time_limit, max_steps, dagger)
        self.seed = seed
        self.loaded: tuple = ()
        self.net: Any = None  # the acting network (a PrimalNet), built on the first rollout

    def demo(self, index: int):
        import numpy as np

        from .training.demos import next_demo

        rng = np.random.default_rng([self.seed, index])
        while True:
            demo, self.loaded = next_demo(rng, *self.args, self.loaded)
            if demo is not None:
                return demo.arrays()

    def rollout(self, cfg, weights: dict, insts: list, seed: int, worlds: list[int]):
        import numpy as np

        from .policy.network import PrimalNet
        from .training.rollouts import RLEpisodes

        if self.net is None or self.net.config != cfg.net:
            self.net = PrimalNet(cfg.net)
        self.net.load_state_dict(weights)
        episodes = RLEpisodes(insts, cfg, [np.random.default_rng([seed, k]) for k in worlds])
        return episodes.rollout(list(episodes.segments_of(self.net)))


class RayTrainingWorkers:
    """``workers`` Ray actors making what the learner learns from: fresh demonstrations, as
    :class:`primal.training.demos.DemoStream` gives them (``get``, ``close``), in index order, saved as shards
    of ``shard_size`` in ``out_dir`` here, where the learner runs (none with ``demos`` False); and the RL
    rounds' rollouts (:meth:`rollouts`)."""

    def __init__(
        self,
        workers: int,
        address: str | None,
        seed: int,
        dist,
        epsilon: float,
        time_limit: float,
        max_steps: int,
        out_dir: str | None = None,
        shard_size: int = 200,
        dagger: tuple = (None, 0.0, 0, "odrm", None, 0.0),
        demos: bool = True,
    ):
        import ray

        self._started = connect(workers, address)
        actor = ray.remote(num_cpus=1)(_TrainingWorker)
        self._actors: list = [actor.remote(seed, dist, epsilon, time_limit, max_steps, dagger) for _ in range(workers)]
        self.seed, self.out_dir, self.shard_size = seed, out_dir, shard_size
        self._in_flight: dict = {}  # object ref -> (index, actor)
        self._ready: dict[int, tuple] = {}
        self._next_index = self._next_out = 0
        self._pending: list = []
        self._shards = 0
        if out_dir is not None:
            Path(out_dir).mkdir(parents=True, exist_ok=True)
        for a in self._actors if demos else ():  # two each, so an actor never waits for the learner to ask
            for _ in range(2):
                self._submit(a)

    def rollouts(self, cfg, weights: dict, insts: Sequence, seed: int) -> list:
        """The rollouts (:class:`primal.training.rollouts.Rollout`) of ``insts`` acting with ``weights``
        throughout: the worlds shared out over the workers in contiguous groups, each group in lockstep,
        world k from a generator seeded with (``seed``, k); so the episodes are the same whatever the worker
        count (:func:`primal.training.rollouts.merge_rollouts` lines their segments up).  Each actor takes its
        worlds after the demonstrations it has in hand."""
        import ray

        shared = ray.put(weights)
        bounds = [len(insts) * i // len(self._actors) for i in range(len(self._actors) + 1)]
        groups = [list(range(bounds[i], bounds[i + 1])) for i in range(len(self._actors))]
        refs = [
            actor.rollout.remote(cfg, shared, [insts[k] for k in group], seed, group)
            for actor, group in zip(self._actors, groups)
            if group
        ]
        return ray.get(refs)

    def _submit(self, actor) -> None:
        self._in_flight[actor.demo.remote(self._next_index)] = (self._next_index, actor)
        self._next_index += 1

    def get(self, timeout: float = 0.0):
        """The next demonstration in index order, waiting up to ``timeout`` seconds; None if it is not done."""
        import ray

        from .training.demos import Demo, save_shard

        deadline = time.monotonic() + timeout
        while self._next_out not in self._ready:
            left = max(0.0, deadline - time.monotonic())
            done, _ = ray.wait(list(self._in_flight), num_returns=1, timeout=left)
            if not done:
                return None
            for ref in done:
                index, actor = self._in_flight.pop(ref)
                self._ready[index] = ray.get(ref)
                self._submit(actor)
        demo = Demo(*self._ready.pop(self._next_out))
        self._next_out += 1
        if self.out_dir is not None:
            self._pending.append(demo)
            if len(self._pending) >= self.shard_size:
                name = f"demos-ray{self.seed}-{self._shards:05d}-{int(time.time())}.npz"
                save_shard(Path(self.out_dir) / name, self._pending)
                self._pending, self._shards = [], self._shards + 1
        return demo

    def close(self) -> None:
        import ray

        for a in self._actors:
            ray.kill(a)
        if self._started:
            ray.shutdown()
