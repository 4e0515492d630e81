"""Trajectories out: one Parquet row per car per sample, streamed in row groups as a run goes.

What SUMO's floating-car-data output gives its users, in the file format pandas, Polars, DuckDB and
Arrow read directly. The columns (``COLUMNS``), SI units, world frame:

======================  ========  ==============================================================
``time``                float64   [s] simulated time of the sample
``car``                 int32     the car's index in the run (a shard's cars keep their global one)
``preset``              string    the car's class name (its preset), dictionary-encoded
``route``               int32     the car's route through the stage's roads
``road``                int32     the road it is on (−1: none)
``lane``                int16     its lane on that road, 0 the leftmost in the direction of travel
                                  (−1: off the road)
``s``                   float32   [m] arc length along that road (closed roads: in [0, length))
``lateral``             float32   [m] offset from the road's centreline, + to the left
``distance``            float64   [m] along its route since its start (unwrapped across laps)
``x``, ``y``, ``z``     float32   [m] centre of mass
``yaw``                 float32   [rad] heading of the car's X axis, atan2 in (−π, π]
``speed``               float32   [m/s] |v|
``acceleration``        float32   [m/s²] along the car's X axis, a finite difference of the
                                  velocity over the control step before the sample
``in_contact``          bool      touching another car (car-to-car contact)
======================  ========  ==============================================================

Rows are sorted by time, then car; a car appears while it is on the road: not while it waits for
its start or after it has been cleared off the road, and never once diverged. The file's key-value
metadata ``bitshox`` is JSON: ``format`` ("bitshox-trajectory"), ``version``, ``stage``, ``hz``,
``cars``, ``roads`` (id, name, length [m], closed, lanes) and ``routes`` (id, roads, length [m],
closed), what ``bitshox traffic-report`` needs to read the file without the stage.

Memory stays flat: samples are buffered up to ``ROW_GROUP`` rows, then written as a row group. The
file is written under a temporary name (``path`` + ``.part``) and renamed when closed, so it appears
complete or not at all, like the other outputs.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..base.files import part_path

FORMAT, VERSION = "bitshox-trajectory", 1
ROW_GROUP = 1 << 20  # rows buffered before a row group is written (~50 MB in Arrow)
COLUMNS = {  # name: NumPy dtype of the column (preset: strings)
    "time": np.float64, "car": np.int32, "preset": None, "route": np.int32, "road": np.int32, "lane": np.int16,
    "s": np.float32, "lateral": np.float32, "distance": np.float64, "x": np.float32, "y": np.float32,
    "z": np.float32, "yaw": np.float32, "speed": np.float32, "acceleration": np.float32, "in_contact": np.bool_,
}
PER_CAR = ("route", "road", "lane", "s", "lateral", "distance", "x", "y", "z", "yaw", "speed", "acceleration",
           "in_contact")  # what each sample gives, one value per car


def schema():
    """The Arrow schema of a trajectory file (without its metadata)."""
    import pyarrow as pa

    types = {np.float64: pa.float64(), np.float32: pa.float32(), np.int32: pa.int32(), np.int16: pa.int16(),
             np.bool_: pa.bool_(), None: pa.dictionary(pa.int32(), pa.string())}
    return pa.schema([(name, types[dtype]) for name, dtype in COLUMNS.items()])


class TrajectoryWriter:
    """Streams samples of a fleet to a Parquet file (module docstring).

    ``TrajectoryWriter(path, names, *, first=0, meta)``: ``names`` one class name per car of this
    fleet, ``first`` the run's index of car 0 (a shard's), ``meta`` the JSON-ready facts of the file's
    ``bitshox`` metadata (stage, hz, cars, roads, routes). ``sample(t, cars, **columns)`` adds one
    sample of the cars ``cars`` (this fleet's indices), each column (n,) for all of this fleet's
    cars. ``close()`` writes the rest and renames the file into place (idempotent)."""

    def __init__(self, path: str | Path, names: Sequence[str], *, first: int = 0, meta: dict):
        import pyarrow as pa
        import pyarrow.parquet as pq

        self.path = Path(path)
        self._writing = part_path(self.path)
        self.classes = list(dict.fromkeys(str(n) for n in names))
        index = {name: k for k, name in enumerate(self.classes)}
        self.class_ids = np.array([index[str(n)] for n in names], np.int32)
        self.first = int(first)
        self.meta = {"format": FORMAT, "version": VERSION, **meta}
        self.schema = schema().with_metadata({"bitshox": json.dumps(self.meta, allow_nan=False)})
        self._dictionary = pa.array(self.classes, pa.string())
        self._writer = pq.ParquetWriter(self._writing, self.schema, compression="zstd")
        self._chunks: list[dict[str, np.ndarray]] = []
        self._rows = 0
        self.rows_written = 0
        self.samples = 0
        self._closed = False

    def sample(self, t: float, cars: np.ndarray, **columns: np.ndarray) -> None:
        """One sample at time t of the cars ``cars`` (indices into this fleet, increasing)."""
        if self._closed:
            raise RuntimeError("TrajectoryWriter: sample() after close()")
        missing = set(PER_CAR) - set(columns)
        if missing:
            raise ValueError(f"TrajectoryWriter.sample: missing column(s) {', '.join(sorted(missing))}")
        cars = np.asarray(cars, np.int64)
        chunk = {"time": np.full(len(cars), t, np.float64), "car": (cars + self.first).astype(np.int32),
                 "preset": self.class_ids[cars]}
        for name in PER_CAR:
            chunk[name] = np.asarray(columns[name])[cars].astype(COLUMNS[name])
        self._chunks.append(chunk)
        self._rows += len(cars)
        self.samples += 1
        if self._rows >= ROW_GROUP:
            self._flush()

    def _flush(self) -> None:
        """The buffered samples as one row group."""
        if not self._rows:
            return
        import pyarrow as pa

        arrays = []
        for name in COLUMNS:
            values = np.concatenate([c[name] for c in self._chunks])
            if name == "preset":
                arrays.append(pa.DictionaryArray.from_arrays(pa.array(values, pa.int32()), self._dictionary))
            else:
                arrays.append(pa.array(values))
        self._writer.write_table(pa.Table.from_arrays(arrays, schema=self.schema))
        self.rows_written += self._rows
        self._chunks, self._rows = [], 0

    def close(self) -> None:
        """Write what is buffered, finish the file and rename it into place. Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._flush()
        self._writer.close()
        os.replace(self._writing, self.path)
