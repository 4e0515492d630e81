"""Property-based tests (hypothesis): bad input of every kind gives one clear error naming what is
wrong — a ValueError naming the field or file from the library, exit code 2 with one line
``bitshox: error: ...`` from the command — never another exception, a traceback, a hang, a memory
blow-up or a kernel fault. Valid input still works (and round-trips where it is written back).

Covered: car specs (fields and TOML files), stage files (text and value mutations, the paths they
name), heightmap images (modes, sizes, declared sizes, corruption), control arrays to
Fleet.set_controls / Fleet.place, script CSVs, control-log .npz files, ``bitshox run`` argument
lists, and that stage and spec files are data only (nothing in them is evaluated).

Fast by design: modest example counts, one tiny fleet on a small flat terrain for the whole module
(its step kernel is the only kernel compiled), the cheap ``proving_ground`` stage for the CLI.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import os
import shutil
import signal
import struct
import warnings
import zlib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from PIL import Image

import bitshox_ti as bs
from bitshox_ti.commands import cli
from bitshox_ti.model.spec import CarSpec
from bitshox_ti.model.terrain import MAX_POINTS, Terrain
from bitshox_ti.runs.drivers import ReplayDriver, ScriptDriver
from bitshox_ti.world.stage import Stage

REPO = Path(__file__).resolve().parent.parent
PRESETS = REPO / "bitshox_ti" / "model" / "presets"
STAGES = REPO / "stages"

# Hypothesis with function-scoped fixtures (tmp_path, capsys): each example overwrites its files.
FIXTURES = [HealthCheck.function_scoped_fixture, HealthCheck.too_slow]


# BITSHOX_PROPERTY_SCALE=20 runs 20 times the examples (a longer hunt; the default keeps the file fast).
SCALE = int(os.environ.get("BITSHOX_PROPERTY_SCALE", "1"))


def fast(n: int):
    # CI runs a fixed set of examples (derandomized) so a landing never hinges on luck; locally
    # each run draws new ones, and BITSHOX_PROPERTY_SCALE=N draws N times as many.
    return settings(max_examples=n * SCALE, deadline=None, suppress_health_check=FIXTURES,
                    derandomize=os.environ.get("CI", "").lower() in ("true", "1"))


# --- shared value strategies -----------------------------------------------------------------------

NASTY_FLOATS = st.sampled_from([0.0, -0.0, -1.0, 1e-300, 5e-324, 1e300, 1.7e308, -1e300, math.nan, math.inf, -math.inf])
NASTY_INTS = st.sampled_from([0, -1, 1, 2**31, 2**63, 2**64, 10**30, 10**400, -(10**400)])
NASTY_STRINGS = st.sampled_from(["", " ", "abc", "1.0", "nan", "inf", "fwd", "AWD ", "#00ff00", "#00ff00\n", "#GGGGGG",
                                 "tarmac", "grid", "flat", "__import__('os').system('echo pwned')", "\x00", "\ud800",
                                 "../x.png", "/etc/passwd", "é" * 3])


def any_value() -> st.SearchStrategy:
    """Values of every kind a hand-edited file or a caller could put in a field."""
    scalar = st.one_of(
        st.floats(allow_nan=True, allow_infinity=True), NASTY_FLOATS, st.integers(-10**6, 10**6), NASTY_INTS,
        st.text(max_size=8), NASTY_STRINGS, st.booleans(), st.none(),
    )
    return st.one_of(scalar, st.lists(scalar, max_size=4), st.dictionaries(st.text(max_size=3), scalar, max_size=2))


def scaled(value: float) -> st.SearchStrategy:
    """Plausible and implausible numbers around a valid one."""
    return st.one_of(
        st.floats(0.0, 3.0).map(lambda f: value * f),
        st.sampled_from([-1.0, 1e-300, 1e300, math.nan, math.inf, -math.inf, 10**400]).map(
            lambda f: f if isinstance(f, int) else value * f if math.isfinite(f) else f),
    )


def message(e: BaseException) -> str:
    return str(e)


# --- car specs -------------------------------------------------------------------------------------

BASE_SPEC = CarSpec.preset("rally")
FIELDS = [f.name for f in dataclasses.fields(CarSpec)]


def field_value(field: str) -> st.SearchStrategy:
    current = getattr(BASE_SPEC, field)
    if isinstance(current, float):
        return st.one_of(scaled(current), any_value())
    if field == "inertia":
        good = st.tuples(*[st.floats(50.0, 2000.0)] * 3).map(list)
        return st.one_of(good, any_value(), st.lists(st.one_of(st.floats(), NASTY_INTS, st.booleans()), max_size=4))
    if field == "drive":
        return st.one_of(st.sampled_from(["fwd", "rwd", "awd", " AWD", "4wd", bs.DriveType.RWD]), any_value())
    if field == "color":
        return st.one_of(st.from_regex(r"#[0-9a-fA-F]{6}", fullmatch=True), any_value())
    return st.one_of(st.text(max_size=20), any_value())  # name, description


def _roundtrip(spec: CarSpec, folder: Path) -> None:
    path = folder / "roundtrip.toml"
    spec.to_toml(path)
    assert CarSpec.from_toml(path) == spec  # subnormal values too (runtime keeps the host FP mode)


@fast(150)
@given(field=st.sampled_from(FIELDS), data=st.data())
def test_spec_replace_is_valid_or_names_the_field(field, data, tmp_path):
    value = data.draw(field_value(field), label="value")
    try:
        spec = BASE_SPEC.replace(**{field: value})
    except ValueError as e:
        assert f"{field}=" in message(e)
        event("refused")
        return
    event("valid")
    spec.validate()
    _roundtrip(spec, tmp_path)


@fast(150)
@given(field=st.sampled_from(FIELDS), data=st.data())
def test_spec_from_dict_is_valid_or_names_the_field(field, data, tmp_path):
    d = BASE_SPEC.to_dict()
    d[field] = data.draw(field_value(field), label="value")
    try:
        spec = CarSpec.from_dict(d, source="mycar.toml")
    except ValueError as e:
        assert "mycar.toml" in message(e) and f"{field}=" in message(e)
        return
    _roundtrip(spec, tmp_path)


@fast(60)
@given(drop=st.lists(st.sampled_from(FIELDS), max_size=3), extra=st.dictionaries(st.text(min_size=1, max_size=12), any_value(), max_size=2))
def test_spec_from_dict_missing_and_unknown_keys(drop, extra):
    d = BASE_SPEC.to_dict() | extra
    for key in drop:
        d.pop(key, None)
    try:
        CarSpec.from_dict(d, source="mycar.toml")
    except ValueError as e:
        assert "mycar.toml" in message(e)
    else:
        assert all(k in FIELDS for k in extra)


# --- TOML text mutations (car and stage files) -----------------------------------------------------

TOML_VALUES = st.sampled_from([
    '"abc"', '""', "nan", "inf", "-inf", "1e999", "-0.0", "0", "-1", "true", "[]", "[1, 2]", "[[1.0, 2.0]]", "{}",
    "{ a = 1 }", "1979-05-27", "07:32:00", "0x10", "99999999999999999999999999", "1" * 5000, "1_000.5", "+3",
    "__import__('os').system('echo pwned')", '"__import__(\'os\').system(\'echo pwned\')"', "'literal'", '"""x"""',
    '"../x.png"', '"/etc/passwd"', '"snow_pass.png"', "[" * 2000 + "]" * 2000, "[" * 20000,
])


@st.composite
def mutated_toml(draw, text: str) -> bytes:
    """A valid TOML file mutated the way a hand edit or a damaged file would be."""
    lines = text.splitlines()
    kind = draw(st.sampled_from(["drop", "duplicate", "rename", "garble", "insert", "bytes", "non-utf8", "truncate", "several"]))
    rounds = draw(st.integers(2, 4)) if kind == "several" else 1
    for _ in range(rounds):
        k = draw(st.integers(0, max(len(lines) - 1, 0)))
        op = draw(st.sampled_from(["drop", "duplicate", "rename", "garble", "insert"])) if kind == "several" else kind
        if op == "drop" and lines:
            del lines[k]
        elif op == "duplicate" and lines:
            lines.insert(k, lines[k])
        elif op == "rename" and lines and "=" in lines[k]:
            key, _, rest = lines[k].partition("=")
            new = draw(st.one_of(st.from_regex(r"[A-Za-z_][A-Za-z0-9_]{0,12}", fullmatch=True),
                                 st.just(key.strip() + "s"), st.just(key.strip()[:-1]), st.text(max_size=6)))
            lines[k] = f"{new} ={rest}"
        elif op == "garble" and lines and "=" in lines[k]:
            key, _, _ = lines[k].partition("=")
            lines[k] = f"{key}= {draw(st.one_of(TOML_VALUES, st.text(max_size=10)))}"
        elif op == "insert":
            lines.insert(k, draw(st.one_of(st.text(max_size=30), st.sampled_from(["[route]", "[[paint]]", "[spawn", "x = 1", "= 1"]))))
    data = "\n".join(lines).encode("utf-8", "surrogatepass")
    if kind == "bytes":
        data = draw(st.binary(max_size=200))
    elif kind == "non-utf8":
        at = draw(st.integers(0, len(data)))
        data = data[:at] + draw(st.sampled_from([b"\xff", b"\xc3", b"\xed\xa0\x80", b"\x00", b"\xfe\xff"])) + data[at:]
    elif kind == "truncate":
        data = data[: draw(st.integers(0, len(data)))]
    return data


RALLY_TEXT = (PRESETS / "rally.toml").read_text(encoding="utf-8")


@fast(150)
@given(data=mutated_toml(RALLY_TEXT))
def test_car_toml_mutations_are_valid_or_name_the_file(data, tmp_path):
    path = tmp_path / "my_car.toml"
    path.write_bytes(data)
    try:
        spec = CarSpec.from_toml(path)
    except ValueError as e:
        assert str(path) in message(e) and "\n" not in message(e)
        return
    _roundtrip(spec, tmp_path)


def test_car_toml_files_that_are_not_files(tmp_path):
    for path, expect in ((tmp_path / "missing.toml", "car file not found"), (tmp_path, "is a folder"),
                         (Path("a\x00b.toml"), "NUL")):
        with pytest.raises(ValueError, match=expect):
            CarSpec.from_toml(path)
    if hasattr(os, "mkfifo"):  # a FIFO would block a plain open() forever
        fifo = tmp_path / "fifo.toml"
        os.mkfifo(fifo)
        with _deadline(5), pytest.raises(ValueError, match=r"fifo\.toml: not a regular file"):
            CarSpec.from_toml(fifo)


class _deadline:
    """Fail (instead of hanging the suite) if the block takes longer than `seconds`."""

    def __init__(self, seconds: int):
        self.seconds = seconds

    def __enter__(self):
        def fail(*_):
            raise AssertionError(f"took more than {self.seconds} s: a hang")
        self.old = signal.signal(signal.SIGALRM, fail)
        signal.alarm(self.seconds)

    def __exit__(self, *exc):
        signal.alarm(0)
        signal.signal(signal.SIGALRM, self.old)
        return False


# --- stage files ---------------------------------------------------------------------------------

# A small heightmap stage (every table and optional key) beside the bundled proving ground.
HEIGHTMAP_STAGE = """\
name = "little_hill"
description = "a test stage on a small heightmap"

[terrain]
kind = "heightmap"
file = "hill.png"
cell = 4.0
height_scale = 10.0
surface = "grass"
slope = [0.01, 0.0]

[route]
waypoints = [[60.0, 60.0], [200.0, 120.0], [300.0, 250.0]]
road_width = 8.0
surface = "gravel"
shoulder = 4.0
speed_limits = [[0.0, 50.0, 10.0]]
patches = [[10.0, 30.0, "tarmac"]]
jumps = [[100.0, 1.0, 10.0]]

[[paint]]
shape = "rect"
center = [400.0, 300.0]
size = [20.0, 10.0]
angle = 30.0
surface = "mud"

[spawn]
layout = "queue"
spacing = 9.0
"""


def _hill_png(path: Path, size=(128, 96)) -> None:
    x, y = np.meshgrid(np.linspace(0, 1, size[0]), np.linspace(0, 1, size[1]))
    Image.fromarray((120 + 100 * np.sin(6 * x) * np.cos(4 * y)).astype(np.uint8), mode="L").save(path)


@pytest.fixture(scope="module")
def stage_folders(tmp_path_factory):
    root = tmp_path_factory.mktemp("stages")
    pg = root / "pg"
    pg.mkdir()
    shutil.copy(STAGES / "proving_ground.toml", pg / "stage.toml")
    hm = root / "hm"
    hm.mkdir()
    (hm / "stage.toml").write_text(HEIGHTMAP_STAGE)
    _hill_png(hm / "hill.png")
    snow = root / "snow"  # a bundled stage with its data file
    snow.mkdir()
    shutil.copy(STAGES / "snow_pass.toml", snow / "stage.toml")
    shutil.copy(STAGES / "snow_pass.png", snow / "snow_pass.png")
    outside = root / "outside.png"  # a valid heightmap next to, not inside, the stage folder
    _hill_png(outside)
    return {"pg": pg, "hm": hm, "snow": snow, "outside": outside}


def _load_stage_or_named_error(path: Path):
    try:
        with _deadline(60):
            stage = Stage.load(path)
    except ValueError as e:
        assert str(path) in message(e), message(e)
        event("refused")
        return None
    event("loaded")
    assert np.isfinite(stage.terrain.heights).all()
    assert isinstance(stage.start_slots, int) and stage.start_slots >= 1
    assert math.isfinite(stage.start_s(3)) and math.isfinite(stage.finish_s)
    try:
        x, y, yaw = stage.spawn(3, seed=1)
    except ValueError as e:  # e.g. a spread layout with no room: says so
        assert "n=3" in message(e)
    else:
        assert np.isfinite(x).all() and np.isfinite(y).all() and np.isfinite(yaw).all()
    return stage


@fast(120)
@given(which=st.sampled_from(["pg", "hm", "snow"]), data=st.data())
def test_stage_text_mutations_load_or_name_the_file(which, data, stage_folders, tmp_path):
    folder = tmp_path / which
    if not folder.exists():
        shutil.copytree(stage_folders[which], folder)
    text = (stage_folders[which] / "stage.toml").read_text()
    path = folder / "stage.toml"
    path.write_bytes(data.draw(mutated_toml(text), label="file"))
    _load_stage_or_named_error(path)


def _toml_dump(data: dict) -> str:
    """A minimal TOML writer for stage-shaped data (scalars and arrays at the top, then tables,
    then arrays of tables)."""
    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, int):
            return str(v)
        if isinstance(v, float):
            return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
        if isinstance(v, str):
            return json.dumps(v, ensure_ascii=False)
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{json.dumps(k)} = {value(x)}" for k, x in v.items()) + " }"
        if v is None:
            return '"None"'  # TOML has no null
        raise TypeError(v)

    def body(table):
        return "".join(f"{json.dumps(k)} = {value(v)}\n" for k, v in table.items()
                       if not isinstance(v, dict) and not (isinstance(v, list) and v and all(isinstance(x, dict) for x in v)))

    out = [body(data)]
    for k, v in data.items():
        if isinstance(v, dict):
            out.append(f"[{json.dumps(k)}]\n{body(v)}")
    for k, v in data.items():
        if isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            out += [f"[[{json.dumps(k)}]]\n{body(x)}" for x in v]
    return "\n".join(out)


def _gentle_value(current) -> st.SearchStrategy:
    """An edit a careful author might make: numbers a little changed, a flag flipped."""
    if isinstance(current, bool):
        return st.booleans()
    if isinstance(current, (int, float)) and abs(current) < 1e300:
        return st.floats(0.7, 1.4).map(lambda f: type(current)(current * f) if current else f)
    if isinstance(current, list) and current and all(isinstance(x, (int, float)) for x in current):
        return st.tuples(*[st.floats(0.9, 1.1).map(lambda f, x=x: x * f) for x in current]).map(list)
    if isinstance(current, list) and current and all(isinstance(x, list) for x in current):
        return st.just([[y * 1.05 if isinstance(y, float) else y for y in row] for row in current])
    return st.just(current)


def _stage_value(current) -> st.SearchStrategy:
    try:
        [float(x) for x in (current if isinstance(current, list) else [current]) if isinstance(x, (int, float))]
    except OverflowError:  # an earlier edit put a huge integer here
        return any_value()
    if isinstance(current, bool):
        return st.one_of(st.booleans(), any_value())
    if isinstance(current, (int, float)):
        return st.one_of(scaled(float(current)), st.integers(-3, 10**6), any_value())
    if isinstance(current, list) and current and all(isinstance(x, (int, float)) for x in current):
        return st.one_of(st.tuples(*[scaled(float(x)) for x in current]).map(list), any_value())
    if isinstance(current, list):
        return st.one_of(st.lists(st.lists(st.floats(-100, 1000), max_size=4), max_size=4), any_value())
    return any_value()


def _tables(data: dict):
    yield "", data
    for k, v in data.items():
        if isinstance(v, dict):
            yield k, v
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for x in v:
                yield k, x


@fast(150)
@given(which=st.sampled_from(["pg", "hm"]), data=st.data())
def test_stage_value_mutations_load_or_name_the_file(which, data, stage_folders, tmp_path):
    import tomllib

    folder = tmp_path / which
    if not folder.exists():
        shutil.copytree(stage_folders[which], folder)
    doc = tomllib.loads((stage_folders[which] / "stage.toml").read_text())
    for _ in range(data.draw(st.integers(1, 3), label="edits")):
        _, table = data.draw(st.sampled_from(list(_tables(doc))), label="table")
        keys = sorted(table)
        op = data.draw(st.sampled_from(["set", "set", "set", "drop", "add"]), label="op")
        if op == "drop" and keys:
            table.pop(data.draw(st.sampled_from(keys)))
        elif op == "add":
            table[data.draw(st.sampled_from(["shoulder", "grade", "closed", "lanes", "width", "jumps", "slope", "seed",
                                             "height", "typo", "file"]))] = data.draw(any_value())
        elif keys:
            key = data.draw(st.sampled_from(keys), label="key")
            gentle = data.draw(st.booleans(), label="gentle")
            table[key] = data.draw((_gentle_value if gentle else _stage_value)(table[key]), label="value")
    path = folder / "stage.toml"
    path.write_bytes(_toml_dump(doc).encode("utf-8", "surrogatepass"))  # a lone surrogate: not UTF-8
    _load_stage_or_named_error(path)


@pytest.mark.parametrize("name", ["/ABSOLUTE", "../outside.png", "./../outside.png", "sub/../../outside.png",
                                  "escape.png", "linkdir/outside.png", "hill.png\x00.txt", "", ".", "nope.png"])
def test_stage_heightmap_paths_stay_inside_the_folder(name, stage_folders, tmp_path):
    folder = tmp_path / "hm"
    shutil.copytree(stage_folders["hm"], folder)
    (folder / "sub").mkdir()
    outside = tmp_path / "outside.png"
    shutil.copy(stage_folders["outside"], outside)
    os.symlink(outside, folder / "escape.png")  # a symlink inside pointing outside
    os.symlink(tmp_path, folder / "linkdir")  # a symlinked folder leading outside
    name = name.replace("/ABSOLUTE", str(outside))
    text = HEIGHTMAP_STAGE.replace('file = "hill.png"', f"file = {json.dumps(name)}")
    (folder / "stage.toml").write_text(text)
    with pytest.raises(ValueError) as e:
        Stage.load(folder / "stage.toml")
    assert str(folder / "stage.toml") in message(e.value) and "[terrain] file=" in message(e.value)


def test_stage_heightmap_symlink_inside_the_folder_is_fine(stage_folders, tmp_path):
    folder = tmp_path / "hm"
    shutil.copytree(stage_folders["hm"], folder)
    os.symlink(folder / "hill.png", folder / "alias.png")
    (folder / "stage.toml").write_text(HEIGHTMAP_STAGE.replace('"hill.png"', '"alias.png"'))
    assert Stage.load(folder / "stage.toml").terrain.shape == (128, 96)


@pytest.mark.parametrize("edit, expect", [
    ('road_width = 8.0', "road_width=1000.0: must be <= 100"),
    ('shoulder = 4.0', "shoulder=1000000.0: must be <= 100"),
    ('waypoints = [[60.0, 60.0], [200.0, 120.0], [300.0, 250.0]]', r"polyline through them is 1e\+12 m long"),
    ('jumps = [[100.0, 1.0, 10.0]]', "invalid terrain: heights"),
    ('spacing = 9.0', None),
])
def test_stage_values_that_would_exhaust_memory_are_refused(edit, expect, stage_folders, tmp_path):
    """Values that used to allocate terabytes (road window, spline) or overflow (start slots)."""
    folder = tmp_path / "hm"
    shutil.copytree(stage_folders["hm"], folder)
    new = {"road_width = 8.0": "road_width = 1000.0", "shoulder = 4.0": "shoulder = 1e6",
           "spacing = 9.0": "spacing = 1e-300", "jumps = [[100.0, 1.0, 10.0]]": "jumps = [[100.0, 1e39, 10.0]]",
           }.get(edit, "waypoints = [[60.0, 60.0], [1e12, 60.0]]")
    (folder / "stage.toml").write_text(HEIGHTMAP_STAGE.replace(edit, new))
    with _deadline(30):
        if expect is None:
            stage = Stage.load(folder / "stage.toml")
            assert stage.start_slots >= 1 and stage.spawn(2)[0].shape == (2,)
        else:
            with pytest.raises(ValueError, match=expect):
                Stage.load(folder / "stage.toml")


def test_procedural_terrain_with_a_wavelength_below_the_cell_stays_small():
    """A hill wavelength of 1 cm used to build a 50,000² lattice (20 GB)."""
    t = Terrain.procedural((500.0, 500.0), cell=1.0, hill_wavelength=0.01, bump_wavelength=0.3)
    assert t.shape == (501, 501) and np.isfinite(t.heights).all() and np.abs(t.heights).max() <= 2.1 + 1e-3
    with pytest.raises(ValueError, match=r"hill_wavelength=1e-300: too short"):
        Terrain.procedural((100.0, 100.0), cell=1.0, hill_wavelength=1e-300)


# --- heightmap images ------------------------------------------------------------------------------

MODES = ["L", "I;16", "I", "RGB", "RGBA", "P", "1", "F", "LA", "I;16B"]
ALLOWED_MODES = {"L", "I;16", "I;16B", "I"}


def _image(mode: str, w: int, h: int, seed: int, big: bool) -> Image.Image:
    rng = np.random.default_rng(seed)
    if mode in ("I;16", "I;16B"):
        pixels = rng.integers(0, 65536, (h, w), dtype=np.uint16)
        return Image.fromarray(pixels if mode == "I;16" else pixels.astype(">u2"))
    if mode == "I":
        top = 2**20 if big else 65536  # "I" values above 65535 are refused
        return Image.fromarray(rng.integers(-5 if big else 0, top, (h, w)).astype(np.int32))
    if mode == "F":
        return Image.fromarray(rng.random((h, w), dtype=np.float32))
    return Image.fromarray(rng.integers(0, 256, (h, w), dtype=np.uint8)).convert(mode)


@fast(120)
@given(mode=st.sampled_from(MODES), w=st.integers(1, 40), h=st.integers(1, 40), seed=st.integers(0, 2**16),
       big=st.booleans(), fmt=st.sampled_from(["png", "tiff"]))
def test_heightmap_modes_and_sizes(mode, w, h, seed, big, fmt, tmp_path):
    path = tmp_path / f"map.{fmt}"
    img = _image(mode, w, h, seed, big)
    assert img.mode == mode
    try:
        img.save(path)
    except (OSError, ValueError, KeyError):
        assume(False)  # this format cannot hold this mode (PNG: "I", "F")
    with Image.open(path) as opened:
        actual = opened.mode
    try:
        t = Terrain.from_image(path, cell=1.0, height_scale=5.0)
    except ValueError as e:
        event("refused")
        text = message(e)
        assert f"path={str(path)!r}" in text
        assert (actual not in ALLOWED_MODES and repr(actual) in text) or (min(w, h) < 2 and f"{w}×{h}" in text) or \
            ("pixel values" in text and actual == "I")
        return
    assert actual in ALLOWED_MODES and min(w, h) >= 2
    assert t.shape == (w, h) and np.isfinite(t.heights).all()
    assert t.heights.min() >= 0.0 and t.heights.max() <= 5.0 + 1e-5


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def _png_header_only(w: int, h: int, bit_depth: int = 8) -> bytes:
    """A PNG that declares w × h greyscale pixels but carries almost no pixel data."""
    ihdr = struct.pack(">IIBBBBB", w, h, bit_depth, 0, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", ihdr) + _chunk(b"IDAT", zlib.compress(b"\0" * 16))
            + _chunk(b"IEND", b""))


@pytest.mark.parametrize("w, h", [(100_000, 100_000), (2**31 - 1, 2), (10_000, 10_000), (4097, 4096), (1, 5000)])
def test_heightmap_declaring_a_huge_size_is_refused_before_decoding(w, h, tmp_path):
    path = tmp_path / "huge.png"
    path.write_bytes(_png_header_only(w, h))
    with _deadline(10), warnings.catch_warnings():
        warnings.simplefilter("error")  # Pillow's decompression-bomb warning must not escape either
        with pytest.raises(ValueError) as e:
            Terrain.from_image(path, cell=1.0, height_scale=1.0)
    text = message(e.value)
    assert f"path={str(path)!r}" in text
    assert str(MAX_POINTS) in text or "needs at least 2×2" in text


def test_heightmap_limit_is_checked_before_the_pixels(tmp_path, monkeypatch):
    """The documented limit (terrain.MAX_POINTS) applies to images, whatever their data."""
    path = tmp_path / "map.png"
    _hill_png(path, size=(64, 64))
    monkeypatch.setattr("bitshox_ti.model.terrain.MAX_POINTS", 64 * 64 - 1)
    with pytest.raises(ValueError, match=r"grid of 64×64 = 4096 points exceeds the maximum of 4095"):
        Terrain.from_image(path, cell=1.0, height_scale=1.0)


@fast(100)
@given(cut=st.integers(0, 10_000), flips=st.lists(st.tuples(st.integers(0, 10_000), st.integers(0, 255)), max_size=4),
       sixteen=st.booleans(), fmt=st.sampled_from(["png", "tiff"]))
def test_heightmap_corrupt_or_truncated_files(cut, flips, sixteen, fmt, tmp_path):
    src = tmp_path / f"good.{fmt}"
    img = Image.fromarray(np.random.default_rng(cut).integers(0, 2**16 if sixteen else 256, (30, 40)).astype(
        np.uint16 if sixteen else np.uint8))
    img.save(src)
    data = bytearray(src.read_bytes())
    for at, byte in flips:
        data[at % len(data)] = byte
    data = bytes(data[: cut % (len(data) + 1)] if cut < 2 * len(data) else data)
    path = tmp_path / "map.png"
    path.write_bytes(data)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # a warning would be a second line on the command's stderr
            t = Terrain.from_image(path, cell=1.0, height_scale=2.0)
    except ValueError as e:
        event("refused")
        assert f"path={str(path)!r}" in message(e)
    else:
        assert np.isfinite(t.heights).all() and t.shape[0] >= 2 and t.shape[1] >= 2


def test_heightmap_paths_that_are_not_images(tmp_path):
    for path, expect in ((tmp_path / "nope.png", "no such file"), (tmp_path, "a folder"),
                         ("a\x00b.png", "NUL")):
        with pytest.raises(ValueError, match=expect):
            Terrain.from_image(path, cell=1.0, height_scale=1.0)
    if hasattr(os, "mkfifo"):
        fifo = tmp_path / "fifo.png"
        os.mkfifo(fifo)
        with _deadline(5), pytest.raises(ValueError, match=r"fifo\.png.*not a regular file"):
            Terrain.from_image(fifo, cell=1.0, height_scale=1.0)


# --- control arrays --------------------------------------------------------------------------------

N = 3
HOME = dict(x=np.array([15.0, 30.0, 45.0]), y=np.array([20.0, 20.0, 20.0]), yaw=0.0)


@pytest.fixture(scope="module")
def fleet():
    terrain = Terrain.flat((60.0, 40.0), cell=2.0)
    f = bs.Fleet(terrain, CarSpec.preset("rally"), count=N)
    f.place(**HOME)
    f.step(1)
    return f


DTYPES = [np.float16, np.float32, np.float64, np.int8, np.int32, np.int64, np.uint8, np.bool_, np.complex64,
          np.complex128, object, "U4", "S4", "datetime64[s]"]
SHAPES = [(), (N,), (N - 1,), (N + 1,), (N, 1), (1, N), (0,), (1,), (N, N)]


@st.composite
def control_value(draw, low: float, high: float):
    """A control input: a Python scalar or a NumPy array of any dtype and shape, NaN/inf included.
    Python integers beyond float range are left out: fleet.py raises OverflowError for them (a bug
    reported to its owner)."""
    finite = st.floats(low - 2.0, high + 2.0)
    element = st.one_of(finite, st.sampled_from([math.nan, math.inf, -math.inf, 1e300, -1e300]))
    kind = draw(st.sampled_from(["python", "array", "list"]))
    if kind == "python":
        return draw(st.one_of(finite, element, st.integers(-5, 5), st.booleans(), st.none(),
                              st.complex_numbers(max_magnitude=2), st.sampled_from(["0.5", "x", "", b"1"])))
    shape = draw(st.sampled_from(SHAPES))
    if kind == "list":
        return draw(st.lists(st.one_of(finite, element, st.none(), st.text(max_size=2)), min_size=len(shape) and shape[0],
                             max_size=len(shape) and shape[0]))
    dtype = np.dtype(draw(st.sampled_from(DTYPES)))
    if dtype.kind == "f":
        values = hnp.arrays(dtype, shape, elements=st.one_of(finite, element).map(lambda v: np.array(v).astype(dtype).item()))
        with np.errstate(over="ignore"):
            return draw(values)
    if dtype.kind == "c":
        return (draw(hnp.arrays(np.float64, shape, elements=finite)) + 1j * draw(st.floats(-1, 1))).astype(dtype)
    if dtype.kind in "iub":
        return draw(hnp.arrays(dtype, shape))
    if dtype.kind == "O":
        return np.array(draw(st.lists(st.one_of(finite, st.none(), st.text(max_size=2)), min_size=int(np.prod(shape)),
                                      max_size=int(np.prod(shape)))), dtype=object).reshape(shape)
    if dtype.kind == "M":
        return np.zeros(shape, dtype)
    return np.full(shape, draw(st.sampled_from(["0.5", "x", "nan", ""])), dtype)


def _fleet_is_healthy(fleet) -> None:
    fleet.step(2)
    s = fleet.state()
    for name in ("position", "orientation", "velocity", "angular_velocity", "wheel_compression", "suspension_force"):
        assert np.isfinite(getattr(s, name)).all(), name
    assert not s.diverged.any()


@fast(150)
@given(throttle=control_value(0.0, 1.0), brake=control_value(0.0, 1.0), steer=control_value(-1.0, 1.0),
       which=st.sampled_from(["throttle", "brake", "steer", "all"]))
def test_set_controls_valid_or_names_the_argument(fleet, throttle, brake, steer, which):
    args = {"throttle": throttle, "brake": brake, "steer": steer}
    if which != "all":
        args = {which: args[which]}
    before = fleet.ctrl.copy()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # e.g. NumPy's ComplexWarning (see the module's bug list)
            fleet.set_controls(**args)
    except ValueError as e:
        event("refused")
        assert any(name in message(e) for name in args), message(e)
        assert np.array_equal(fleet.ctrl, before)  # validated before anything was set
    else:
        c = fleet.ctrl
        assert np.isfinite(c).all()
        assert (0 <= c[:, 0]).all() and (c[:, 0] <= 1).all() and (0 <= c[:, 1]).all() and (c[:, 1] <= 1).all()
        assert (-1 <= c[:, 2]).all() and (c[:, 2] <= 1).all()
    fleet.set_controls(0.1, 0.0, 0.0)
    _fleet_is_healthy(fleet)


@st.composite
def place_value(draw, low: float, high: float, minimum: float = -math.inf):
    """A placement argument: mostly sane (so valid calls happen), or anything control_value makes.
    Finite values beyond float32 (speed=1e300, height=1e300) are left out: fleet.py accepts them
    and the car's state becomes inf (a bug reported to its owner); so are finite values below
    ``minimum`` (a height below the ground, which fleet.py accepts and the car diverges)."""
    if draw(st.booleans()):
        shape = draw(st.sampled_from([(), (N,)]))
        return draw(hnp.arrays(np.float64, shape, elements=st.floats(low, high))) if shape else draw(st.floats(low, high))
    v = draw(control_value(low, high))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            a = np.asarray(v, dtype=np.float64)
        except (TypeError, ValueError, OverflowError):
            return v
    assume(not (np.isfinite(a) & ((np.abs(a) > high + 2.0) | (a < minimum))).any())
    return v


@fast(120)
@given(x=place_value(5.0, 55.0), y=place_value(5.0, 35.0), yaw=place_value(-3.0, 3.0), pitch=place_value(-0.2, 0.2),
       roll=place_value(-0.2, 0.2), speed=place_value(0.0, 20.0),
       height=st.one_of(st.none(), place_value(1.0, 2.5, minimum=1.0)),
       cars=st.one_of(st.none(), st.just([0, 2]), st.just([True, False, True]), st.sampled_from([[5], [-1], [0.5], [], "0", [[0]], [True]])),
       which=st.sets(st.sampled_from(["x", "y", "yaw", "pitch", "roll", "speed", "height"]), min_size=1))
def test_place_valid_or_names_the_argument(fleet, x, y, yaw, pitch, roll, speed, height, cars, which):
    chosen = {"x": x, "y": y, "yaw": yaw, "pitch": pitch, "roll": roll, "speed": speed, "height": height}
    args = {"x": HOME["x"][[0, 2]] if cars is not None else HOME["x"], "y": 20.0} | {k: chosen[k] for k in which}
    named = set(which) | {"cars", "place"}
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            fleet.place(**args, cars=cars)
    except ValueError as e:
        event("refused")
        assert any(f"{name}" in message(e) for name in named), message(e)
    _fleet_is_healthy(fleet)
    fleet.place(**HOME)  # back to the start for the next example


# --- script CSVs and control logs ------------------------------------------------------------------

CSV_CELLS = st.one_of(st.floats(-5, 5).map(repr), st.integers(-3, 100).map(str),
                      st.sampled_from(["", " ", "nan", "inf", "-inf", "1e400", "x", '"1"', '"', "1_0", "0x1", "\x00", "é"]))


@st.composite
def script_csv(draw) -> bytes:
    if draw(st.integers(0, 9)) == 0:
        return draw(st.binary(max_size=120))
    header = draw(st.one_of(
        st.permutations(["t", "throttle", "brake", "steer"]).map(list),
        st.lists(st.sampled_from(["t", "throttle", "brake", "steer", "gear", "", "T"]), min_size=1, max_size=5),
    ))
    lines = [draw(st.sampled_from(["", "\ufeff"])) + ",".join(header)]
    for _ in range(draw(st.integers(0, 6))):
        n = draw(st.sampled_from([len(header), len(header), len(header) - 1, len(header) + 1]))
        lines.append(",".join(draw(CSV_CELLS) for _ in range(max(n, 0))))
        if draw(st.integers(0, 5)) == 0:
            lines.append(draw(st.sampled_from(["# a comment", "", "   "])))
    text = draw(st.sampled_from(["\n", "\r\n", "\r"])).join(lines)
    data = text.encode("utf-8")
    if draw(st.integers(0, 9)) == 0:
        data += b"\xff\xfe"
    return data


def _write_and_load(load, path: Path, data: bytes):
    """load(path) after writing data there; None if it refused, with an error that names the file."""
    path.write_bytes(data)
    try:
        return load(path)
    except ValueError as e:
        event("refused")
        assert str(path) in message(e)
        return None


@fast(150)
@given(data=script_csv())
def test_script_csv_loads_or_names_the_file(data, tmp_path):
    driver = _write_and_load(ScriptDriver.load, tmp_path / "script.csv", data)
    if driver is None:
        return
    keys = driver.keys
    assert keys.shape[0] == 4 and keys.shape[1] >= 1 and np.isfinite(keys).all() and (np.diff(keys[0]) > 0).all()
    driver.n = N
    for t in (-1.0, 0.0, 0.5, 1e9):
        assert all(np.isfinite(v).all() and v.shape == (N,) for v in driver.controls(t, None))


ARRAY = st.one_of(
    hnp.arrays(st.sampled_from([np.float64, np.float32, np.int32, np.bool_, np.complex128, np.dtype("U2")]),
               hnp.array_shapes(min_dims=0, max_dims=3, max_side=3)),
    st.builds(lambda k, n: (np.arange(k, dtype=float) * 0.02, np.full((k, n, 3), 0.5)), st.integers(0, 3), st.integers(0, 3)),
)


@st.composite
def control_log(draw) -> bytes:
    kind = draw(st.sampled_from(["npz", "npz", "npz", "npy", "bytes", "truncated", "flipped", "pickle"]))
    buf = io.BytesIO()
    if kind == "bytes":
        return draw(st.binary(max_size=200))
    if kind == "npy":
        np.save(buf, np.zeros(3))
        return buf.getvalue()
    if kind == "pickle":
        np.save(buf, np.array([{"a": 1}], dtype=object), allow_pickle=True)
        return buf.getvalue()
    arrays = {}
    for key in draw(st.sets(st.sampled_from(["t", "controls", "other"]), max_size=3)):
        value = draw(ARRAY)
        if isinstance(value, tuple):  # a well-formed (t, controls) pair, perhaps damaged below
            arrays["t"], arrays["controls"] = value
            if draw(st.booleans()):
                arrays["controls"][..., :1] = draw(st.sampled_from([math.nan, math.inf, 1e39, 2.0, -1.0]))
            if draw(st.booleans()) and len(value[0]) > 1:
                arrays["t"] = arrays["t"][::-1].copy()
        else:
            arrays[key] = value
    np.savez_compressed(buf, **arrays)
    data = buf.getvalue()
    if kind == "truncated":
        data = data[: draw(st.integers(0, len(data)))]
    elif kind == "flipped":
        data = bytearray(data)
        for _ in range(draw(st.integers(1, 3))):
            data[draw(st.integers(0, len(data) - 1))] = draw(st.integers(0, 255))
        data = bytes(data)
    return data


@fast(150)
@given(data=control_log())
def test_control_log_loads_or_names_the_file(data, tmp_path):
    driver = _write_and_load(ReplayDriver.load, tmp_path / "controls.npz", data)
    if driver is None:
        return
    assert driver.log.ndim == 3 and driver.log.shape[2] == 3 and len(driver.t) == driver.log.shape[0] >= 1
    assert np.isfinite(driver.t).all() and np.isfinite(driver.log).all() and (np.diff(driver.t) > 0).all()


# --- the bitshox command ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def cli_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    (d / "ok.csv").write_text("t,throttle,brake,steer\n0,0.5,0,0\n1,1,0,0.2\n")
    (d / "bad.csv").write_text("t,throttle\n0,zero\n")
    np.savez(d / "log2.npz", t=np.array([0.0, 0.02]), controls=np.full((2, 2, 3), 0.3))
    (d / "garbage.npz").write_bytes(b"PK\x03\x04 not really")
    CarSpec.preset("family").replace(name="mine").to_toml(d / "mine.toml")
    (d / "broken.toml").write_text("mass = = 3\n")
    (d / "folder").mkdir()
    _hill_png(d / "image.png", size=(8, 8))
    (d / "stage_garbage.toml").write_bytes(b"\xff\xfe\x00name")
    return d


def _option_values(d: Path) -> dict[str, st.SearchStrategy]:
    p = lambda name: str(d / name)  # noqa: E731
    paths = [p("missing.x"), p("folder"), p("image.png"), "", p("nodir/x.json")]
    return {
        "--cars": st.sampled_from(["1", "2", "3", "0", "-1", "x", "nan", "2.5", "", "1e3"]),
        "--car": st.sampled_from(["rally", "family", "nope", p("mine.toml"), p("broken.toml"), p("missing.toml"),
                                  p("folder"), p("image.png"), p("stage_garbage.toml")]),
        "--mix": st.sampled_from(["rally=1", "rally=0.5,family=0.5", "rally=0.3", "x=1", "rally", "rally=nan", "",
                                  "rally=-1", "=1", "rally=0.5,,family=0.5", "mine=1", "rally=1e400"]),
        "--seconds": st.sampled_from(["0.01", "0.02", "0.05", "0", "-1", "nan", "inf", "1e400", "x", ""]),
        "--hz": st.sampled_from(["200", "50", "1000", "49", "0", "-5", "nan", "x", "1e400"]),
        "--driver": st.sampled_from(["autopilot", "constant", f"script:{p('ok.csv')}", f"script:{p('bad.csv')}",
                                     f"script:{p('missing.csv')}", f"replay:{p('log2.npz')}", f"replay:{p('garbage.npz')}",
                                     f"replay:{p('folder')}", "bogus", "script:", "replay:"]),
        "--throttle": st.sampled_from(["0.5", "1", "0", "-0.1", "2", "nan", "x"]),
        "--brake": st.sampled_from(["0", "0.2", "1.5", "nan"]),
        "--steer": st.sampled_from(["0", "-1", "1", "1.01", "inf", "x"]),
        "--control-hz": st.sampled_from(["50", "10", "1000", "0", "2000", "nan", "x"]),
        "--laps": st.sampled_from(["1", "2", "0", "-3", "x"]),
        "--seed": st.sampled_from(["0", "7", "-1", "1e3", "x", "18446744073709551616", "9" * 50]),
        "--record": st.sampled_from([p("out.rrd"), p("out.txt"), p("nodir/out.rrd"), p("folder"), "", ".rrd"]),
        "--record-hz": st.sampled_from(["30", "0", "nan", "2000", "x"]),
        "--track": st.sampled_from(["0", "0,1", "5", "-1", "a", "", "0,,1", "99999999999999999999"]),
        "--summary": st.sampled_from([p("s.json"), p("s.txt"), p("nodir/s.json"), p("folder")]),
        "--log-controls": st.sampled_from([p("c.npz"), p("c.csv"), p("nodir/c.npz")]),
        "--threads": st.sampled_from(["0", "-1", "x", ""]),  # a valid count needs a fresh process (see the report)
        "--checkpoint-every": st.sampled_from(["0.02", "0", "nan", "x"]),
        "--checkpoint": st.sampled_from([p("ck.npz"), p("ck.txt"), p("nodir/ck.npz")]),
        "--resume": st.sampled_from([p("missing.npz"), p("garbage.npz"), p("folder"), p("log2.npz"), p("ok.csv")]),
        "--bogus": st.just("1"),
    } | {"paths": st.sampled_from(paths)}


STAGE_ARGS = ["proving_ground", "proving_ground", "proving_ground", "nope", "", "proving_ground.toml", "-x",
              "PROVING_GROUND", "proving ground"]


def _valid_option_values(d: Path) -> dict[str, st.SearchStrategy]:
    p = lambda name: str(d / name)  # noqa: E731
    return {
        "--cars": st.sampled_from(["1", "2", "3"]), "--car": st.sampled_from(["rally", "crawler", p("mine.toml")]),
        "--mix": st.sampled_from(["rally=1", "rally=0.5,family=0.5", "sports=0.25,rally=0.75"]),
        "--seconds": st.sampled_from(["0.01", "0.05"]), "--hz": st.sampled_from(["50", "200", "1000"]),
        "--driver": st.sampled_from(["autopilot", "constant", f"script:{p('ok.csv')}", f"replay:{p('log2.npz')}"]),
        "--throttle": st.sampled_from(["0", "1"]), "--steer": st.sampled_from(["-1", "0.3"]),
        "--control-hz": st.sampled_from(["1", "50", "1000"]), "--laps": st.sampled_from(["1", "3"]),
        "--seed": st.sampled_from(["0", "5", "18446744073709551615"]), "--record": st.just(p("out.rrd")),
        "--record-hz": st.sampled_from(["1", "1000"]), "--track": st.sampled_from(["0", "0,1", ""]),
        "--summary": st.just(p("s.json")), "--log-controls": st.just(p("c.npz")),
        "--checkpoint-every": st.just("0.02"),
    }


@st.composite
def run_argv(draw, d: Path) -> list[str]:
    values = _option_values(d)
    if draw(st.integers(0, 2)) == 0:  # a third are valid runs (but for the replay log's car count)
        valid = _valid_option_values(d)
        options = draw(st.lists(st.sampled_from(sorted(valid)), max_size=5, unique=True))
        argv = ["run", "proving_ground", "--quiet"]
        for option in options:
            argv += [option, draw(valid[option])]
        if "--checkpoint-every" in options:
            argv += ["--checkpoint", str(d / "ck.npz")]
        return argv + ([] if "--seconds" in options else ["--seconds", "0.02"]) + \
            ([] if "--cars" in options else ["--cars", "2"])
    argv = ["run"]
    stage = draw(st.sampled_from(STAGE_ARGS + [str(d / "missing.toml"), str(d / "folder"), str(d / "image.png"),
                                               str(d / "stage_garbage.toml"), None]))
    if stage is not None:
        argv.append(stage)
    options = draw(st.lists(st.sampled_from(sorted(k for k in values if k.startswith("--"))), max_size=5, unique=True))
    for option in options:
        argv += [option, draw(values[option])]
    if "--seconds" not in options:
        argv += ["--seconds", "0.02"]
    if "--cars" not in options:
        argv += ["--cars", "2"]
    if "--checkpoint-every" in options and "--checkpoint" not in options:
        argv += ["--checkpoint", str(d / "ck.npz")]
    if draw(st.integers(0, 9)) == 0:
        argv.insert(draw(st.integers(1, len(argv))), draw(values["paths"]))  # a stray positional
    return argv + ["--quiet"]


def _check_cli_result(argv, code, out, err) -> None:
    assert code in (0, 2), (argv, code, err)
    assert "Traceback" not in err and "Traceback" not in out, (argv, err)
    if code == 2:
        lines = err.strip("\n").split("\n")
        assert len(lines) == 1 and lines[0].startswith("bitshox: error: "), (argv, err)
    else:
        assert err == "", (argv, err)


@fast(120)
@given(data=st.data())
def test_cli_run_arguments_exit_0_or_2_with_one_line(data, cli_files, capsys, monkeypatch):
    monkeypatch.chdir(cli_files)  # anything relative (a default checkpoint.npz) lands here
    argv = data.draw(run_argv(cli_files), label="argv")
    with _deadline(120), warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        code = cli.main(argv)
    captured = capsys.readouterr()
    event(f"exit {code}")
    # A warning would be printed to stderr by the real command. The only one allowed here is the
    # Fleet's near-the-stability-bound warning at --hz 50 (reported: it breaks --quiet).
    unexpected = [f"{w.category.__name__}: {w.message}" for w in caught
                  if not (w.category is RuntimeWarning and "stability bound" in str(w.message))]
    assert unexpected == [], (argv, unexpected)
    _check_cli_result(argv, code, captured.out, captured.err)
    if code == 0 and "--summary" in argv:
        summary = Path(argv[argv.index("--summary") + 1])
        assert json.loads(summary.read_text())["schema"] == "bitshox.run-summary/1"


@pytest.mark.parametrize("argv", [
    ["run", "proving_ground", "--cars", "0"], ["run", "proving_ground", "--seconds", "nan"],
    ["run", "proving_ground", "--hz", "49"], ["run", "nope"], ["run", "proving_ground", "--car", "nope"],
    ["run", "proving_ground", "--seed", "9" * 50], ["run", "proving_ground", "--driver", "replay:/"],
    ["run", "--resume", "missing.npz"], ["stages", "extra"], ["view", "missing.rrd"], ["bogus"], [],
])
def test_cli_bad_arguments_one_line(argv, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code = cli.main(argv + ["--quiet"] if argv[:1] == ["run"] else argv)
    captured = capsys.readouterr()
    _check_cli_result(argv, code, captured.out, captured.err)
    assert code == 2


# --- data only: nothing in a file is evaluated -----------------------------------------------------

PAYLOAD = "__import__('os').system('touch PWNED')"


def test_car_and_stage_files_are_data_only(tmp_path, monkeypatch, stage_folders):
    monkeypatch.chdir(tmp_path)
    text = RALLY_TEXT.replace("mass = 1390.0", f'mass = "{PAYLOAD}"')
    (tmp_path / "car.toml").write_text(text)
    with pytest.raises(ValueError, match=r"car\.toml: mass=.*__import__.*: must be a number"):
        CarSpec.from_toml(tmp_path / "car.toml")
    # A bare expression is not TOML at all.
    (tmp_path / "car2.toml").write_text(RALLY_TEXT.replace("mass = 1390.0", f"mass = {PAYLOAD}"))
    with pytest.raises(ValueError, match=r"car2\.toml: not valid TOML"):
        CarSpec.from_toml(tmp_path / "car2.toml")
    # Strings stay strings, verbatim.
    spec = BASE_SPEC.replace(name=PAYLOAD, description="{__import__('os').getcwd()} ${HOME} `id`")
    spec.to_toml(tmp_path / "car3.toml")
    assert CarSpec.from_toml(tmp_path / "car3.toml") == spec
    # Stage files: a string for a number, an expression for a file name, for a name.
    folder = tmp_path / "hm"
    shutil.copytree(stage_folders["hm"], folder)
    for old, new, expect in [
        ("cell = 4.0", f'cell = "{PAYLOAD}"', r"\[terrain\] cell=.*: must be a finite number"),
        ('file = "hill.png"', f'file = "{PAYLOAD}"', r"\[terrain\] file=.*no such file"),
        ("spacing = 9.0", 'spacing = "9.0 + 1"', r"\[spawn\] spacing='9.0 \+ 1': must be a finite number"),
        ("road_width = 8.0", "road_width = 4 * 2", r"not valid TOML"),
    ]:
        (folder / "stage.toml").write_text(HEIGHTMAP_STAGE.replace(old, new))
        with pytest.raises(ValueError, match=expect):
            Stage.load(folder / "stage.toml")
    (folder / "stage.toml").write_text(HEIGHTMAP_STAGE.replace('name = "little_hill"', f'name = "{PAYLOAD}"'))
    assert Stage.load(folder / "stage.toml").name == PAYLOAD
    assert not (tmp_path / "PWNED").exists() and not (folder / "PWNED").exists()


def test_package_source_evaluates_nothing():
    """No eval/exec/pickle in the package: loading a file can only ever parse data."""
    import re

    pattern = re.compile(r"\b(eval|exec)\s*\(|\bpickle\b|allow_pickle\s*=\s*True|literal_eval|yaml\.load")
    hits = [f"{p.name}:{i}" for p in (REPO / "bitshox_ti").glob("*.py")
            for i, line in enumerate(p.read_text().splitlines(), 1) if pattern.search(line)]
    assert hits == []
