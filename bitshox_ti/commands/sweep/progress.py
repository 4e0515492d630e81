"""The sweep's progress: :class:`ProgressBar`, a rich bar on stderr (variants done, best so far,
ETA, and when a batch compiles the kernels) or a callback given a dict after every batch."""

from __future__ import annotations


class ProgressBar:
    """Progress: a rich bar on stderr (variants done, best so far, ETA), or a callback's dicts."""

    def __init__(self, progress, objective: str, direction: str):
        self.callback = progress if callable(progress) else None
        self.objective, self.direction = objective, direction
        self.progress = None
        self.total, self.count = 0, 0

    def start(self, total: int, already: int, rows: dict) -> None:
        self.total, self.count = total, already
        if self.callback is None:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            self.progress = Progress(
                TextColumn("{task.fields[status]}"), TextColumn("[bold]variants {task.fields[count]}/{task.total:g}"),
                BarColumn(), TextColumn("best {task.fields[best]}"), TimeElapsedColumn(), TextColumn("ETA"),
                TimeRemainingColumn(), console=Console(stderr=True), transient=False)
            self.task = self.progress.add_task("sweep", total=total, completed=already, count=already, best="-",
                                               status="")
            self.progress.start()
        self.done(0, rows)

    def partial(self, job: dict, p: dict) -> None:
        """In-process: a batch's run is under way (fraction of its simulated time), or its first
        step is about to compile the kernels (run's ``compiling``: said, as `bitshox run` does)."""
        if self.progress is not None:
            frac = min(p["sim_time"] / p["seconds"], 1.0) if p["seconds"] else 0.0
            from ...runs.run import COMPILING

            status = COMPILING if p.get("compiling") else ""
            self.progress.update(self.task, completed=self.count + frac * len(job["variants"]), status=status,
                                 refresh=bool(status))

    def done(self, n: int, rows: dict) -> None:
        self.count += n
        ok = [r for r in rows.values() if r["status"] == "ok"]
        best = (min if self.direction == "min" else max)(ok, key=lambda r: r["objective"]) if ok else None
        if self.progress is not None:
            text = f"{self.objective} {best['objective']:.5g} (v{best['variant']})" if best else "-"
            self.progress.update(self.task, completed=self.count, count=self.count, best=text)
        elif self.callback is not None:
            self.callback({"done": self.count, "total": self.total,
                           "best": None if best is None else best["objective"],
                           "best_variant": None if best is None else best["variant"]})

    def close(self) -> None:
        if self.progress is not None:
            self.progress.stop()

