"""Running variants: the :class:`Evaluator` checks each variant against the spec, splits the rest
into batches for its executor (this process or Ray) and records every row as its batch finishes
(the rows so far, the journal, the progress bar)."""

from __future__ import annotations

import math

from .batch import invalid_row, variant_error
from .executors import LocalExecutor, RayExecutor
from .journal import Journal
from .options import SweepOptions
from .progress import ProgressBar


class Evaluator:
    """Evaluates variants for one sweep; ``rows`` holds every row so far (the resumed ones too)."""

    def __init__(self, stage, job: dict, opts: SweepOptions, journal: Journal | None, done: dict[int, dict]):
        self.job, self.journal, self.done = job, journal, done  # job: the settings every batch carries
        self.batch_cars = opts.batch_cars
        self.rows = dict(done)
        self.evaluated = 0  # variants this call ran
        self.batches = 0  # fleet runs this call made
        self.bar = ProgressBar(opts.progress, opts.objective_name, opts.direction) if opts.progress else None
        self.executor = (RayExecutor(stage, opts.ray, crash=opts.crash_worker) if opts.ray is not None
                         else LocalExecutor(stage, progress_hook=(self.bar.partial if self.bar else None)))

    @property
    def processes(self) -> int:
        """Processes that ran this call's batches (this one, or Ray workers)."""
        return len(self.executor.pids) if self.batches else 0

    def start(self, total: int) -> None:
        """The sweep holds ``total`` variants (those resumed included)."""
        if self.bar is not None:
            self.bar.start(total, len(self.done), self.rows)

    def record(self, new_rows: list[dict]) -> None:
        for r in new_rows:
            self.rows[r["variant"]] = r
        if self.journal is not None:
            self.journal.append(new_rows)
        if self.bar is not None:
            self.bar.done(len(new_rows), self.rows)

    def evaluate(self, variants: list[dict]) -> None:
        """Validate, batch and run these variants; record every row as its batch finishes."""
        job = self.job
        todo, invalid = [], []
        for v in variants:
            error = variant_error(job["base"], v["params"], job["fields"], job["dt"])
            (invalid.append(invalid_row(v, error)) if error else todo.append(v))
        if invalid:
            self.record(invalid)
        if not todo:
            return
        repeats, ex = job["repeats"], self.executor
        per = max(1, self.batch_cars // repeats)
        if ex.workers > 1:  # spread the work: a few batches per worker
            per = max(1, min(per, math.ceil(len(todo) / (4 * ex.workers))))
        jobs = [dict(job, variants=todo[i:i + per]) for i in range(0, len(todo), per)]
        for _job, new_rows in ex.map(jobs):
            self.evaluated += len(new_rows)
            self.batches += 1
            self.record(new_rows)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        self.executor.close()
