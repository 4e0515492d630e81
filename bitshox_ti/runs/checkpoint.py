"""Run checkpoints: the whole run (fleet, driver, outcomes, start field, settings) in one .npz, data
only (no pickles), written atomically; a resumed run continues bit-identically."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..base.files import read_npz, write_atomic
from ..fleet import Fleet

RUN_CHECKPOINT_SCHEMA = "bitshox.run-checkpoint/1"


def _flatten(prefix: str, d: dict, arrays: dict, plain: dict) -> None:
    """Arrays of a nested state dict under "prefix/key" names; everything else JSON-ready."""
    for key, value in d.items():
        if isinstance(value, np.ndarray):
            arrays[f"{prefix}/{key}"] = value
        elif isinstance(value, dict) and key != "meta":
            sub: dict = {}
            _flatten(f"{prefix}/{key}", value, arrays, sub)
            plain[key] = sub
        else:
            plain[key] = value


def _unflatten(prefix: str, plain: dict, arrays: dict) -> dict:
    out = {}
    for key, value in plain.items():
        out[key] = _unflatten(f"{prefix}/{key}", value, arrays) if isinstance(value, dict) and key != "meta" else value
    for name, value in arrays.items():
        head, _, key = name.rpartition("/")
        if head == prefix:
            out[key] = value
    return out


def write_checkpoint(path, fleet: Fleet, run_state: dict, driver: str, driver_state: dict, outcomes: dict) -> None:
    """Save a whole run (see ``run``) to a .npz, atomically; data only (no pickles)."""
    arrays = {f"fleet/{k}": v for k, v in fleet.checkpoint_arrays().items()}
    plain: dict = {"schema": RUN_CHECKPOINT_SCHEMA, "driver_type": driver}
    for prefix, d in (("run", run_state), ("driver", driver_state), ("outcomes", outcomes)):
        sub: dict = {}
        _flatten(prefix, d, arrays, sub)
        plain[prefix] = sub
    arrays["meta"] = np.array(json.dumps(plain, allow_nan=True))

    def write(tmp: Path) -> None:
        with tmp.open("wb") as fh:
            np.savez_compressed(fh, **arrays)

    write_atomic(path, write)


def load_checkpoint(path) -> dict:
    """The parts of a run checkpoint: fleet (a Fleet), run, driver and outcomes state dicts,
    driver_type."""
    data = read_npz(path, "run checkpoint")
    try:
        plain = json.loads(str(data.pop("meta")))
    except (KeyError, ValueError) as e:
        raise ValueError(f"{path}: not a Bit Shox run checkpoint: {e}") from None
    if plain.get("schema") != RUN_CHECKPOINT_SCHEMA:
        raise ValueError(f"{path}: checkpoint schema {plain.get('schema')!r}; this version reads {RUN_CHECKPOINT_SCHEMA!r}")
    try:
        fleet_arrays = {k[len("fleet/"):]: v for k, v in data.items() if k.startswith("fleet/")}
        out = {"fleet": Fleet.from_checkpoint_arrays(fleet_arrays, source=str(path)),
               "driver_type": str(plain["driver_type"])}
        for prefix in ("run", "driver", "outcomes"):
            out[prefix] = _unflatten(prefix, plain[prefix], data)
        run_state = out["run"]
        n = out["fleet"].n_cars
        for key in ("spawn_x", "spawn_y", "spawn_yaw", "slot_mate", "waiting"):
            if np.shape(run_state[key]) != (n,):
                raise ValueError(f"run/{key} does not have one value per car")
        if len(run_state["names"]) != n:
            raise ValueError("run/names does not have one name per car")
    except (KeyError, TypeError, IndexError, AttributeError, ValueError) as e:
        if isinstance(e, ValueError) and str(e).startswith(str(path)):
            raise  # already names the file
        raise damaged(path, e) from None
    return out


def damaged(path, e: Exception) -> ValueError:
    """The one-line error for a checkpoint whose contents do not fit this version's run."""
    return ValueError(f"{path}: damaged or incompatible run checkpoint: {_describe(e)}")


def _describe(e: Exception) -> str:
    """A loader's exception in a few words (a KeyError names the missing key)."""
    return f"missing {e}" if isinstance(e, KeyError) else str(e)
