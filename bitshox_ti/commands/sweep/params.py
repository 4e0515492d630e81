"""The varied parameters: the ``vary`` and ``--vary`` syntax, :class:`Param` (a range or a list of
values over one car field or an axle pair), their checks against the base spec, the grid's point
counts, and the variants' points (a grid, random or Sobol samples)."""

from __future__ import annotations

import dataclasses
import difflib
import itertools
import math
import numbers
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np

from ...model.spec import AXLE_FIELDS, CarSpec, numeric_fields
from .errors import EXTRA_HINT

DEFAULT_GRID = 8  # points per range parameter when --grid is not given
MAX_VARIANTS = 10_000_000


def varying_fields() -> list[str]:
    """Names ``vary`` accepts: every numeric car field, ``drive`` (a list of values), and the
    per-axle shorthands (``friction`` sets friction_front and friction_rear to one value)."""
    return numeric_fields() + ["drive"] + list(AXLE_FIELDS)


@dataclasses.dataclass(frozen=True)
class Param:
    """One varied parameter: a range [low, high] or a list of values, applied to ``fields``."""

    name: str
    fields: tuple[str, ...]
    low: float | None = None
    high: float | None = None
    values: tuple | None = None  # a list of values instead of a range

    @property
    def is_range(self) -> bool:
        return self.values is None

    def describe(self) -> str:
        return f"{self.low!r}:{self.high!r}" if self.is_range else ",".join(map(str, self.values))

    def value(self, u: float):
        """The value at u in [0, 1] (a list: its floor(u·k)-th value)."""
        if self.is_range:
            return float(min(max(self.low + u * (self.high - self.low), self.low), self.high))
        return self.values[min(int(u * len(self.values)), len(self.values) - 1)]


def parse_vary(text: str) -> tuple[str, Any]:
    """``NAME=LOW:HIGH`` or ``NAME=V1,V2,...`` (the ``--vary`` syntax) -> (name, (low, high) or [values])."""
    name, sep, rhs = text.partition("=")
    name, rhs = name.strip(), rhs.strip()
    if not sep or not name or not rhs:
        raise ValueError(f"--vary {text!r}: expected NAME=LOW:HIGH or NAME=V1,V2,... "
                         f"(e.g. spring_front=20000:80000 or drive=fwd,awd)")
    if ":" in rhs:
        lo, sep2, hi = rhs.partition(":")
        try:
            return name, (float(lo), float(hi))
        except ValueError:
            raise ValueError(f"--vary {text!r}: LOW and HIGH must be numbers, e.g. {name}=20000:80000") from None
    values = [v.strip() for v in rhs.split(",")]
    if any(not v for v in values):
        raise ValueError(f"--vary {text!r}: an empty value in the list")
    out = []
    for v in values:
        try:
            out.append(float(v))
        except ValueError:
            out.append(v)
    return name, out


def make_params(base: CarSpec, vary: dict[str, Any], *, what: str = "vary") -> list[Param]:
    """Check ``vary`` ({name: (low, high) or [values]}) against the base spec: the names are car
    fields (or axle shorthands), the ranges are not empty, and each end of a range (each listed
    value) is accepted by the spec with the other varied fields somewhere in theirs. Combinations
    the spec refuses are not errors: the sweep reports them as invalid variants."""
    if not isinstance(vary, dict) or not vary:
        raise ValueError(f"{what}: give at least one parameter to vary, e.g. spring_front=20000:80000")
    allowed = varying_fields()
    params = []
    seen: dict[str, str] = {}
    for name, spec in vary.items():
        label = f"{'--vary ' if what == '--vary' else 'vary '}{name}={_show_range(spec)}"
        if not isinstance(name, str) or name not in allowed:
            close = difflib.get_close_matches(str(name), allowed, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ValueError(f"{label}: unknown car field {name!r}{hint}; fields that can vary: {', '.join(allowed)}")
        fields = (f"{name}_front", f"{name}_rear") if name in AXLE_FIELDS else (name,)
        for f in fields:
            if f in seen:
                raise ValueError(f"{label}: {f} is already varied by {seen[f]}")
            seen[f] = name
        if isinstance(spec, tuple) and len(spec) == 2 and name != "drive":
            lo, hi = spec
            if any(isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v) for v in spec):
                raise ValueError(f"{label}: LOW and HIGH must be finite numbers")
            lo, hi = float(lo), float(hi)
            if not lo < hi:
                raise ValueError(f"{label}: empty range; expected LOW:HIGH with LOW < HIGH")
            param = Param(name, fields, low=lo, high=hi)
        elif isinstance(spec, (list, tuple)):
            values = list(spec)
            if not values:
                raise ValueError(f"{label}: an empty list of values")
            if name == "drive":
                bad = [v for v in values if str(v).strip().lower() not in ("fwd", "rwd", "awd")]
                if bad:
                    raise ValueError(f"{label}: drive={bad[0]!r}: must be one of 'fwd', 'rwd', 'awd'")
                values = [str(v).strip().lower() for v in values]
            else:
                bad = [v for v in values if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v)]
                if bad:
                    raise ValueError(f"{label}: {bad[0]!r} is not a finite number")
                values = [float(v) for v in values]
            if len(set(values)) != len(values):
                raise ValueError(f"{label}: a value is listed twice")
            param = Param(name, fields, values=tuple(values))
        else:
            if name == "drive":
                raise ValueError(f"{label}: drive takes a list of values, e.g. drive=fwd,awd")
            raise ValueError(f"{label}: expected a range (LOW, HIGH) or a list of values")
        params.append(param)
    for param in params:
        _check_accepted(base, param, [p for p in params if p is not param], what)
    return params


def _check_accepted(base: CarSpec, param: Param, others: list[Param], what: str) -> None:
    """Each end of a range (each listed value) must be a spec the base accepts with the other
    varied parameters somewhere in theirs (their ends and middles are tried): a value no
    combination can make valid is an error; combinations that fail are reported variants."""
    label = f"{'--vary ' if what == '--vary' else 'vary '}{param.name}={param.describe()}"
    choices = [[o.low, (o.low + o.high) / 2, o.high] if o.is_range else list(o.values) for o in others]
    for v in ([param.low, param.high] if param.is_range else list(param.values)):
        mine = {f: v for f in param.fields}
        reason = None
        for combo in itertools.islice(itertools.product(*choices), 4096):
            try:
                base.replace(**{f: c for o, c in zip(others, combo) for f in o.fields}, **mine)
                break
            except ValueError as e:
                reason = reason or e
        else:
            try:  # the reason with the others at the base spec's values, where that fails too
                base.replace(**mine)
            except ValueError as e:
                reason = e
            text = str(reason)
            own = any(text.startswith(f"{f}=") for f in param.fields)
            raise ValueError(f"{label}: the car spec refuses " + ("it: " if own else f"{_fields_text(param.fields)}={v!r}: ")
                             + text)


def _fields_text(fields: Sequence[str]) -> str:
    return "/".join(fields)


def _show_range(spec: Any) -> str:
    if isinstance(spec, tuple) and len(spec) == 2:
        return f"{spec[0]!r}:{spec[1]!r}"
    if isinstance(spec, (list, tuple)):
        return ",".join(map(str, spec))
    return repr(spec)


def parse_grid(text: str | int | Sequence[int] | None, params: Sequence[Param], *, what: str = "--grid") -> list[int]:
    """Points per range parameter: one count for all (``16``) or one per range parameter in order
    (``16x16``); list parameters always take all their values."""
    ranges = [p for p in params if p.is_range]
    if text is None:
        counts = [DEFAULT_GRID] * len(ranges)
    else:
        if isinstance(text, str):
            try:
                counts = [int(c) for c in text.lower().split("x")]
            except ValueError:
                raise ValueError(f"{what} {text!r}: expected point counts like 16 or 16x16") from None
        elif isinstance(text, int):
            counts = [text]
        else:
            counts = list(text)
        if len(counts) == 1:
            counts = counts * len(ranges)
        if len(counts) != len(ranges):
            names = ", ".join(p.name for p in ranges) or "none"
            raise ValueError(f"{what} {text!r}: {len(counts)} counts for {len(ranges)} range parameter(s) ({names})")
        bad = [c for c in counts if isinstance(c, bool) or not isinstance(c, int) or c < 2]
        if bad:
            raise ValueError(f"{what} {text!r}: each count must be an integer >= 2")
    total = math.prod(counts) * math.prod(len(p.values) for p in params if not p.is_range)
    if total > MAX_VARIANTS:
        raise ValueError(f"{what} {text!r}: {total:,} variants; at most {MAX_VARIANTS:,}")
    return counts


def grid_points(params: Sequence[Param], counts: Sequence[int]) -> list[dict]:
    """Every combination, the first parameter varying slowest."""
    axes, k = [], 0
    for p in params:
        if p.is_range:
            axes.append([float(v) for v in np.linspace(p.low, p.high, counts[k])])
            k += 1
        else:
            axes.append(list(p.values))
    grids = np.meshgrid(*[np.arange(len(a)) for a in axes], indexing="ij")
    idx = np.stack([g.ravel() for g in grids], axis=1)
    return [{p.name: axes[j][i[j]] for j, p in enumerate(params)} for i in idx]


def unit_samples(method: str, n: int, d: int, seed: int) -> np.ndarray:
    """(n, d) points in [0, 1): uniform random (NumPy, PCG64) or scrambled Sobol (SciPy); the first
    n of a larger draw are the same points."""
    if method == "random":
        return np.random.Generator(np.random.PCG64(seed)).random((n, d))
    try:
        from scipy.stats import qmc
    except ImportError:
        raise ValueError(f"method 'sobol' needs SciPy: {EXTRA_HINT}") from None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "balance properties" for n not a power of 2: fine here
        return qmc.Sobol(d, scramble=True, rng=np.random.default_rng(seed)).random(n)


def expand(params: dict, fields: dict[str, tuple[str, ...]]) -> dict:
    """Car-field changes of a variant: a shorthand like ``friction`` sets both axles."""
    return {f: value for name, value in params.items() for f in fields[name]}


def params_of(row: dict, params: Sequence[Param]) -> dict:
    """The varied parameters' values of a table row (a variant's ``params``)."""
    return {p.name: row[p.name] for p in params}

