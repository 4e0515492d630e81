"""Where batches run: :class:`LocalExecutor` (one after another in this process) or
:class:`RayExecutor` (Ray tasks, a batch whose worker dies run again up to ``RAY_MAX_RETRIES``
times). Both yield (job, rows) as batches finish."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

from .batch import run_batch
from .errors import SweepError

RAY_MAX_RETRIES = 3  # a batch whose worker dies is run again this many times


def ray_batch(stage, job: dict) -> tuple[list[dict], int]:
    """A Ray task: its own process, its own Taichi runtime (one thread: Ray gives each task a CPU)."""
    from ...kernels import runtime

    runtime.init(threads=1)
    rows = run_batch(stage, job)
    if job.get("crash"):  # tests: the worker dies `times` times, after the work, before replying
        marker, times = job["crash"]
        died = Path(marker).read_text().count("\n") if os.path.exists(marker) else 0
        if died < times:
            with open(marker, "a") as fh:
                fh.write(f"{os.getpid()}\n")
            os._exit(1)
    return rows, os.getpid()


class LocalExecutor:
    """Batches one after another in this process (``progress_hook(job, p)``: run's progress dicts)."""

    workers = 1

    def __init__(self, stage, progress_hook=None):
        self.stage, self.progress_hook = stage, progress_hook
        self.pids = {os.getpid()}

    def map(self, jobs: list[dict]) -> Iterator[tuple[dict, list[dict]]]:
        from ...kernels import runtime

        runtime.ensure_init()
        for job in jobs:
            hook = None if self.progress_hook is None else (lambda p, job=job: self.progress_hook(job, p))
            yield job, run_batch(self.stage, job, progress=hook)

    def close(self):
        pass


class RayExecutor:
    """Batches as Ray tasks (``max_retries``: a batch whose worker dies runs again elsewhere)."""

    def __init__(self, stage, address: str, crash: tuple[str, int] | None = None):
        try:
            import ray
        except ImportError:
            raise ValueError("--ray needs Ray: pip install 'bitshox_ti[ray]'") from None
        import logging

        self.ray = ray
        self.own = not ray.is_initialized()
        if self.own:
            kwargs = {"include_dashboard": False, "logging_level": logging.WARNING, "configure_logging": True}
            try:
                if address in (None, "", "local"):
                    ray.init(**kwargs)
                else:
                    ray.init(address=address, **kwargs)
            except (ConnectionError, RuntimeError, ValueError) as e:
                raise ValueError(f"--ray {address}: cannot start or join a Ray cluster: {e}") from None
        self.workers = max(1, int(ray.cluster_resources().get("CPU", 1)))
        self.stage_ref = ray.put(stage)
        self.task = ray.remote(max_retries=RAY_MAX_RETRIES, num_cpus=1)(ray_batch)
        self.crash = crash
        self.pids: set[int] = set()

    def map(self, jobs: list[dict]) -> Iterator[tuple[dict, list[dict]]]:
        ray = self.ray
        pending = {}
        for k, job in enumerate(jobs):
            if self.crash and k == 0:
                job = dict(job, crash=self.crash)
            pending[self.task.remote(self.stage_ref, job)] = job
        try:
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                for ref in done:
                    job = pending.pop(ref)
                    try:
                        rows, pid = ray.get(ref)
                    except ray.exceptions.RayError as e:
                        first = _squeeze_whitespace(str(e)).strip()[:300]
                        raise SweepError(f"a Ray task failed (after {RAY_MAX_RETRIES} retries if its worker died): "
                                         f"{type(e).__name__}: {first}") from None
                    self.pids.add(pid)
                    yield job, rows
        finally:
            for ref in pending:  # interrupted: do not leave work running on the cluster
                ray.cancel(ref, force=True)

    def close(self):
        if self.own:
            self.ray.shutdown()


def _squeeze_whitespace(text: str) -> str:
    """Every run of whitespace (newlines, tabs, spaces) as one space: Ray's tracebacks in one line."""
    return " ".join(text.split())
