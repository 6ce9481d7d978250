"""Ray workers: the evaluation study's runs spread over processes on this machine or over a cluster.

Ray is imported here only, and only when ``--workers`` asks for it: without
the flag everything runs in one process, as before.  A run's result depends
on its planner, its instance and its index alone (the planners draw from
``seed + k``), so the study's results are the same whatever the worker count
and whichever worker runs what; only the timings differ.

    primal eval --workers 2 ...                         # a local Ray with 2 CPUs, started and stopped here
    ray start --head --num-cpus 8                       # a cluster's head (each other node: ray start --address ...)
    primal eval --workers 16 --ray-address HEAD:6379 ...

Every node of a cluster needs this project installed (the same commit,
``scripts/setup.sh`` or ``pip install -e ros_ws/src/primal``) and the model
file at the same path.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator, Sequence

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
