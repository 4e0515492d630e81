"""Checkers of the values read from a TOML file: each takes (key, value) and returns the value
(converted where needed) or raises a ValueError saying "key=value: what is allowed"; ``read`` and
``read_kind`` check a whole table against a schema (key → (checker, default or REQUIRED)), and
``where`` prefixes the errors with the file and the table. The stage file's schema is built from
them in ``bitshox_ti.world.stage``; ``bitshox_ti.world.route`` checks its arguments with them.
"""

from __future__ import annotations

import contextlib
import difflib
import math
import numbers
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..model.surfaces import Surface, surface_names

REQUIRED = object()


def number(*, gt: float | None = None, ge: float | None = None,
           le: float | None = None) -> Callable[[str, Any], float]:
    def check(key: str, value: Any) -> float:
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise ValueError(f"{key}={show(value)}: must be a finite number")
        try:
            finite = math.isfinite(value)
        except OverflowError:  # an integer beyond float range
            finite = False
        if not finite:
            raise ValueError(f"{key}={show(value)}: must be a finite number")
        if gt is not None and not value > gt:
            raise ValueError(f"{key}={value!r}: must be > {gt:g}")
        if ge is not None and not value >= ge:
            raise ValueError(f"{key}={value!r}: must be >= {ge:g}")
        if le is not None and not value <= le:
            raise ValueError(f"{key}={value!r}: must be <= {le:g}")
        return float(value)

    return check


def show(value: Any) -> str:
    """repr() of a value for an error message; an integer too long to print is summarised."""
    try:
        return repr(value)
    except ValueError:  # int beyond sys.get_int_max_str_digits()
        return f"<an integer of {value.bit_length()} bits>"


def integer(*, ge: int) -> Callable[[str, Any], int]:
    def check(key: str, value: Any) -> int:
        if isinstance(value, bool) or not isinstance(value, int) or value < ge:
            raise ValueError(f"{key}={show(value)}: must be an integer >= {ge}")
        return value

    return check


def pair(*, gt: float | None = None) -> Callable[[str, Any], tuple[float, float]]:
    coordinate = number(gt=gt)

    def check(key: str, value: Any) -> tuple[float, float]:
        if not isinstance(value, list) or len(value) != 2:
            raise ValueError(f"{key}={value!r}: must be a pair [x, y]")
        return coordinate(f"{key}[0]", value[0]), coordinate(f"{key}[1]", value[1])

    return check


def choice(*options: str) -> Callable[[str, Any], str]:
    def check(key: str, value: Any) -> str:
        if value not in options:
            raise ValueError(f"{key}={value!r}: must be one of {', '.join(map(repr, options))}")
        return value

    return check


def boolean(key: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise ValueError(f"{key}={value!r}: must be true or false")
    return value


def text(key: str, value: Any) -> str:
    if not isinstance(value, str):
        raise ValueError(f"{key}={value!r}: must be a string")
    return value


def surface(key: str, value: Any) -> Surface:
    if not isinstance(value, str):
        raise ValueError(f"{key}={value!r}: must be a surface name, one of {surface_names()}")
    return Surface.parse(value, field=key)


def as_is(key: str, value: Any) -> Any:
    return value  # validated where it is used (Route.from_waypoints, build.check_jumps)


def rows(field: str, value: Any, columns: tuple[tuple[str, Callable[[str, Any], Any]], ...]) -> list[list]:
    """A list of rows [c1, c2, ...], each column checked by its checker; ValueError names the row."""
    if not isinstance(value, (list, tuple, np.ndarray)):
        raise ValueError(f"{field}={value!r}: must be a list of [{', '.join(n for n, _ in columns)}] rows")
    checked = []
    for k, row in enumerate(value):
        if not isinstance(row, (list, tuple, np.ndarray)) or len(row) != len(columns):
            raise ValueError(f"{field}[{k}]={row!r}: must be [{', '.join(n for n, _ in columns)}]")
        checked.append([check(f"{field}[{k}] {name}", v) for (name, check), v in zip(columns, row)])
    return checked


def arc_ranges(field: str, rows: list[list], length: float) -> None:
    """Rows [s_from, s_to, ...] must satisfy 0 <= s_from < s_to <= length."""
    for k, (s_from, s_to, *_) in enumerate(rows):
        if not 0.0 <= s_from < s_to <= length:
            raise ValueError(f"{field}[{k}]={rows[k]!r}: must have 0 <= s_from < s_to <= the route's length {length:.1f} m")


# --- tables ------------------------------------------------------------------------------------

Schema = dict[str, tuple[Callable[[str, Any], Any], Any]]  # key → (checker, default or REQUIRED)


def read(table: Any, schema: Schema, what: str = "") -> dict[str, Any]:
    """The table's values checked against `schema`, defaults filled in. Unknown keys (with the
    closest allowed one) and missing required keys are errors; `what` qualifies the allowed set."""
    if not isinstance(table, dict):
        raise ValueError(f"must be a table, got {table!r}")
    for key in table:
        if key not in schema:
            close = difflib.get_close_matches(key, list(schema), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ValueError(f"unknown key {key!r}{hint}; allowed{what}: {', '.join(schema)}")
    for key, (_, default) in schema.items():
        if default is REQUIRED and key not in table:
            raise ValueError(f"missing required key {key!r}")
    return {key: check(key, table[key]) if key in table else default for key, (check, default) in schema.items()}


def read_kind(table: Any, key: str, kinds: dict[str, Schema]) -> tuple[str, dict[str, Any]]:
    """A table whose allowed keys depend on its `key` (kind, shape, layout) value."""
    if not isinstance(table, dict):
        raise ValueError(f"must be a table, got {table!r}")
    if key not in table:
        raise ValueError(f"missing required key {key!r}")
    kind = choice(*kinds)(key, table[key])
    return kind, read(table, kinds[kind], f" for {key}={kind!r}")


@contextlib.contextmanager
def where(file: Path, table: str):
    """Prefix ValueErrors raised inside with the file and the table they concern."""
    try:
        yield
    except ValueError as e:
        raise ValueError(f"{file}: {table}{e}") from None


@contextlib.contextmanager
def within(table: str):
    """Prefix ValueErrors raised inside with the table they concern (``where`` adds the file)."""
    try:
        yield
    except ValueError as e:
        raise ValueError(f"{table}{e}") from None
