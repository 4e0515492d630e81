"""What a sweep keeps on disk to be continued: ``results.csv`` (the :class:`Journal`, its columns and
cells, written to round-trip exactly) and ``sweep.json`` (the sweep's definition, claimed by the
folder: the same sweep again continues it, a different one is refused)."""

from __future__ import annotations

import csv
import io
import json
import os
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from ... import __version__
from ...base.files import write_atomic
from ...model.spec import CarSpec
from .batch import driver_config, driver_facts
from .objectives import COUNTS, METRICS
from .options import SweepOptions
from .params import Param

SCHEMA = "bitshox.sweep/1"


def table_columns(params: Sequence[Param]) -> list[str]:
    """results.csv's columns, in order: ids, the varied parameters, the figures, the error."""
    return (["variant", "generation", "status"] + [p.name for p in params] + ["objective", "objective_std", "repeats"]
            + list(METRICS) + list(COUNTS) + ["error"])


INT_COLUMNS = {"variant", "generation", "repeats", *COUNTS}
TEXT_COLUMNS = {"status", "error", "drive"}


def cell(v) -> str:
    """A value as results.csv writes it (None: an empty cell)."""
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)  # round-trips exactly: a resumed table is the same to the bit
    return str(v)


def parse_cell(column: str, text: str):
    """A cell of results.csv read back as ``cell`` wrote it."""
    if column in TEXT_COLUMNS:
        return text
    if text == "":
        return None
    return int(text) if column in INT_COLUMNS else float(text)


class Journal:
    """``results.csv``: rows appended (and flushed to disk) as batches finish; read back on resume."""

    def __init__(self, path: Path, columns: list[str]):
        self.path, self.columns = path, columns

    def load(self) -> dict[int, dict]:
        """Rows already written, by variant; a torn last line (a crash mid-write) is dropped."""
        if not self.path.exists():
            return {}
        text = self.path.read_text(encoding="utf-8")
        complete, _, torn = text.rpartition("\n")
        lines = (complete + "\n") if complete else ""
        reader = csv.reader(io.StringIO(lines))
        try:
            header = next(reader)
        except StopIteration:
            header = []
        if header and header != self.columns:
            raise ValueError(f"{self.path}: its columns {header} are not this sweep's {self.columns}")
        rows = {}
        for k, cells in enumerate(reader, start=2):
            if len(cells) != len(self.columns):
                raise ValueError(f"{self.path}: line {k}: {len(cells)} values for {len(self.columns)} columns")
            try:
                row = {c: parse_cell(c, t) for c, t in zip(self.columns, cells)}
            except ValueError as e:
                raise ValueError(f"{self.path}: line {k}: {e}") from None
            rows[row["variant"]] = row
        if torn or not header:  # rewrite without the torn line (or with a header)
            self._write(sorted(rows.values(), key=lambda r: r["variant"]), self.path)
        return rows

    def append(self, rows: Iterable[dict]) -> None:
        new = not self.path.exists()
        with self.path.open("a", encoding="utf-8", newline="") as fh:
            w = csv.writer(fh, lineterminator="\n")
            if new:
                w.writerow(self.columns)
            for row in rows:
                w.writerow([cell(row.get(c)) for c in self.columns])
            fh.flush()
            os.fsync(fh.fileno())

    def finish(self, rows: list[dict]) -> None:
        """Rewrite the table sorted by variant (atomically)."""
        write_atomic(self.path, lambda tmp: self._write(rows, tmp))

    def _write(self, rows: list[dict], path: Path) -> None:
        with path.open("w", encoding="utf-8", newline="") as fh:
            w = csv.writer(fh, lineterminator="\n")
            w.writerow(self.columns)
            for row in rows:
                w.writerow([cell(row.get(c)) for c in self.columns])
            fh.flush()
            os.fsync(fh.fileno())


def claim(path: Path, definition: dict, complete: bool = False) -> None:
    """Write the sweep's definition, or check that the folder holds this same sweep."""
    if path.exists() and not complete:
        try:
            old = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as e:
            raise ValueError(f"{path}: not a sweep definition: {e}") from None
        old.pop("complete", None)
        new = json.loads(json.dumps(definition))
        if old != new:
            diff = [k for k in sorted(set(old) | set(new)) if old.get(k) != new.get(k)]
            raise ValueError(f"{path.parent}: holds a different sweep ({', '.join(diff)} differ); "
                             f"use another --out folder, or delete this one to start over")
        return
    text = json.dumps({**definition, "complete": complete}, indent=2) + "\n"
    write_atomic(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def stage_digest(stage) -> str:
    """The stage's content (terrain and route), so that a resumed sweep is on the same stage
    whatever the path it was loaded from."""
    import hashlib

    h = hashlib.sha256()
    t = stage.terrain
    for a in (t.heights, t.surfaces, np.array([t.cell, *t.origin]), stage.route.points,
              np.array([stage.route.width, float(stage.route.closed)]), stage.route.speed_limit, stage.route.surface):
        h.update(np.ascontiguousarray(a).tobytes())
    h.update(f"{stage.spawn_layout} {stage.spawn_spacing!r} {stage.spawn_lanes}".encode())
    return h.hexdigest()[:16]


def sweep_definition(stage, base: CarSpec, params: Sequence[Param], opts: SweepOptions) -> dict:
    """sweep.json's content: what makes two sweeps the same (``opts`` validated)."""
    drv = driver_config(opts.driver)
    return {
        "schema": SCHEMA, "bitshox_version": __version__, "stage": stage.name, "stage_digest": stage_digest(stage),
        "base_spec": base.to_dict(), "vary": {p.name: ([p.low, p.high] if p.is_range else list(p.values)) for p in params},
        "method": opts.method, "grid": opts.grid if opts.method == "grid" else None,
        "samples": opts.samples if opts.method != "grid" else None,
        "popsize": opts.popsize, "tolerance": opts.tolerance, "repeats": opts.repeats, "objective": opts.objective_name,
        "direction": opts.direction, "seconds": float(opts.seconds), "hz": float(opts.hz), "seed": opts.seed,
        "driver": ({k: v for k, v in drv.items()} if drv["kind"] == "autopilot"
                   else {"kind": type(drv["driver"]).__name__, **driver_facts(drv["driver"])}),
    }


def open_journal(out: Path | None, definition: dict, columns: list[str]) -> tuple[Journal | None, dict[int, dict]]:
    """(the journal, the rows it already holds) of the folder ``out``, claimed for this sweep; no
    journal and no rows without a folder."""
    if out is None:
        return None, {}
    if out.exists() and not out.is_dir():
        raise ValueError(f"out={str(out)!r}: is a file, not a folder")
    out.mkdir(parents=True, exist_ok=True)
    claim(out / "sweep.json", definition)
    journal = Journal(out / "results.csv", columns)
    return journal, journal.load()
