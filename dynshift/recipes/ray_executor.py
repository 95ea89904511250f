"""Recipe steps as Ray tasks: the same steps, spread over a Ray cluster.

Each step is a task that runs `runner.run_step` on some worker: the step's own `python -m
dynshift.cli` process, with declared resources (one CPU, so one torch thread; `train` also takes
a GPU when the cluster has one). The workdir and Minari root must be a path every worker sees (a
shared filesystem: NFS, a cluster volume, or a mounted object store such as s3fs or gcsfuse); a
recipe's relative paths are made absolute where the runner starts. Ray retries a task whose
worker died (`max_retries`); the lost attempt's step process dies with its worker
(PR_SET_PDEATHSIG), its output was never renamed into place (every output is atomic), and the
retry finds the same state a rerun would: SAC and IQL resume from their last checkpoint.

Optional: ``pip install dynshift[ray]``; the local executor needs no Ray.
"""

from __future__ import annotations

from concurrent.futures import Future
from typing import Any

from dynshift.core.errors import DynshiftError
from dynshift.recipes.recipe import Recipe, Step

RETRIES = 3  # attempts after a lost worker


class RayExecutor:
    """Submits steps to Ray: a local instance, or the cluster at `address`."""

    def __init__(self, address: str | None) -> None:
        try:
            import ray
        except ImportError:
            raise DynshiftError("--executor ray needs Ray: pip install 'dynshift[ray]'") from None
        self.ray = ray
        self.started = not ray.is_initialized()
        if self.started:
            try:
                ray.init(
                    address=address,
                    ignore_reinit_error=True,
                    log_to_driver=False,
                    include_dashboard=False,
                )
            except (ConnectionError, ValueError, RuntimeError) as exc:
                reason = " ".join(str(exc).split())[:200]
                raise DynshiftError(f"cannot reach a Ray cluster at {address}: {reason}") from None
        self.gpus = float(ray.cluster_resources().get("GPU", 0))
        self.task = ray.remote(_step_task)

    def submit(self, recipe: Recipe, step: Step, step_hash_: str) -> Future[dict[str, Any]]:
        gpus = 1 if step.run == "train" and self.gpus else 0
        options = {"num_cpus": 1, "num_gpus": gpus, "max_retries": RETRIES}
        ref = self.task.options(**options).remote(recipe, step, step_hash_)
        future: Future[dict[str, Any]] = ref.future()
        return future

    def close(self) -> None:
        if self.started:
            self.ray.shutdown()


def _step_task(recipe: Recipe, step: Step, step_hash_: str) -> dict[str, Any]:
    from dynshift.recipes.runner import run_step

    return run_step(recipe, step, step_hash_, threads=1)  # its one declared CPU
