"""The package's front door: a cheap ``import bitshox_ti``, its lazy public names, and the old flat
import paths of 0.1 (bitshox_ti.legacy) still working."""

import importlib
import importlib.util
import subprocess
import sys

import pytest

import bitshox_ti as bs
from bitshox_ti import legacy


def _python(code: str) -> str:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return out.stdout.strip()


def test_import_loads_neither_taichi_nor_the_commands():
    loaded = _python("import sys, bitshox_ti; print(sorted(m for m in sys.modules if m.startswith(('bitshox', 'taichi'))))")
    assert loaded == "['bitshox_ti', 'bitshox_ti.legacy']"


@pytest.mark.parametrize("name", bs.__all__)
def test_every_public_name_resolves(name):
    assert getattr(bs, name) is not None
    assert name in dir(bs)


def test_public_names_are_the_defining_modules_objects():
    from bitshox_ti.commands.sweep import sweep
    from bitshox_ti.fleet import Fleet
    from bitshox_ti.model.spec import CarSpec
    from bitshox_ti.world.stage import stages

    assert bs.Fleet is Fleet and bs.CarSpec is CarSpec and bs.sweep is sweep and bs.stages is stages


def test_an_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'Flet'"):
        bs.Flet  # noqa: B018


@pytest.mark.parametrize("old", sorted(legacy.MOVED))
def test_old_module_paths_read_the_new_modules(old):
    module = importlib.import_module(f"bitshox_ti.{old}")
    home = importlib.import_module(f"bitshox_ti.{legacy.MOVED[old][0]}")
    public = [n for n in vars(home) if not n.startswith("_")]
    assert public and all(getattr(module, n) is getattr(home, n) for n in public)


def test_old_paths_pinned_by_earlier_issues():
    from bitshox_ti.run import COMPILING, run
    from bitshox_ti.shard import Shard, load_summary, merge_summaries
    from bitshox_ti.step import is_compiled, launch, step_kernel

    from bitshox_ti.fleet import Fleet, FleetState
    from bitshox_ti.runs import run as run_module

    assert run is run_module.run and COMPILING == run_module.COMPILING
    assert Fleet is bs.Fleet and FleetState is bs.FleetState
    assert callable(step_kernel) and callable(launch) and callable(is_compiled)
    assert Shard.parse("1/2", 10).range == range(5, 10) and callable(load_summary) and callable(merge_summaries)


def test_names_that_left_a_module_still_in_its_place_are_found():
    from bitshox_ti import fleet
    from bitshox_ti.physics import figures

    for name in legacy.MOVED_NAMES["fleet"]:
        assert getattr(fleet, name) is getattr(figures, name)
    from bitshox_ti.fleet import axle_loads  # noqa: F401  (as 0.1 code wrote it)

    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        fleet.nope  # noqa: B018


def test_api_names_win_over_old_modules_of_the_same_name():
    importlib.import_module("bitshox_ti.sweep")  # the old module path
    if importlib.util.find_spec("bitshox_ti.stages") is not None:  # installed: the bundled stage files
        importlib.import_module("bitshox_ti.stages")  # (run from a checkout, they are its stages/ folder)
    assert callable(bs.sweep) and not isinstance(bs.sweep, type(sys))
    assert "gravel_forest" in bs.stages()
    importlib.import_module("bitshox_ti.runtime")  # the old path of a module that is itself an API name
    assert bs.runtime is importlib.import_module("bitshox_ti.kernels.runtime")


def test_writing_through_an_old_path_changes_the_new_module(monkeypatch):
    from bitshox_ti.model import terrain

    old, before = importlib.import_module("bitshox_ti.terrain"), terrain.MAX_POINTS
    monkeypatch.setattr(old, "MAX_POINTS", 20)
    assert terrain.MAX_POINTS == 20 and old.MAX_POINTS == 20
    monkeypatch.undo()
    assert terrain.MAX_POINTS == before


def test_python_dash_m_runs_the_old_cli_path():
    out = subprocess.run([sys.executable, "-m", "bitshox_ti.cli", "--help"], capture_output=True, text=True)
    assert out.returncode == 0 and "usage: bitshox" in out.stdout
