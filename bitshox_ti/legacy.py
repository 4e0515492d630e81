"""Import paths of the flat layout of 0.1 (``bitshox_ti.fleet``, ``bitshox_ti.run``, ``bitshox_ti.step``,
...) kept working. Each old module name is a thin module that reads and writes the names of the
modules that now hold its code (the same objects: classes, functions and settings are shared), found
by a meta-path finder that the package installs when it is imported. ``python -m bitshox_ti.cli``
runs too."""

from __future__ import annotations

import importlib
import importlib.machinery
import sys
import types
from collections import ChainMap

# old module (under bitshox_ti) → the modules that hold its names now, the main one first
MOVED: dict[str, tuple[str, ...]] = {
    "files": ("base.files",),
    "quat": ("base.quat",),
    "rng": ("base.rng",),
    "lanes": ("physics.lanes",),
    "layout": ("physics.layout",),
    "approx": ("physics.approx",),
    "suspension": ("physics.suspension",),
    "tires": ("physics.tires",),
    "pacejka": ("physics.pacejka",),
    "powertrain": ("physics.powertrain",),
    "aero": ("physics.aero",),
    "body": ("physics.body",),
    "raycast": ("physics.raycast",),
    "surfaces": ("model.surfaces",),
    "terrain": ("model.terrain",),
    "spec": ("model.spec",),
    "runtime": ("kernels.runtime",),
    "step": ("kernels.classic", "kernels.launch"),
    "step_sim": ("kernels.sim", "kernels.launch"),
    "stage": ("world.stage", "world.route", "world.build", "world.checks"),
    "telemetry": ("outputs.telemetry", "outputs.scene", "outputs.columns", "outputs.blueprint", "outputs.names"),
    "run": ("runs.run", "runs.checkpoint", "runs.start", "runs.summary", "base.files"),
    "drivers": ("runs.drivers",),
    "outcomes": ("runs.outcomes",),
    "shard": ("runs.shard", "runs.summary"),
    "cli": ("commands.cli", "commands.cli.main", "commands.cli.run", "commands.cli.catalog", "commands.cli.drive",
            "commands.args", "physics.figures"),
    "sweep": ("commands.sweep", "commands.sweep.options", "commands.sweep.params", "commands.sweep.objectives",
              "commands.sweep.errors", "commands.sweep.batch", "commands.sweep.executors", "commands.sweep.journal",
              "commands.sweep.optimise", "commands.sweep.cli"),
    "drive": ("commands.drive", "commands.drive.session", "commands.drive.input", "commands.drive.pads",
              "commands.drive.handler", "commands.drive.gears", "commands.drive.window", "commands.drive.view",
              "commands.drive.pacing"),
    "bench": ("commands.bench",),
}
PACKAGE = __name__.rpartition(".")[0]

# Names that modules still in their old place held in 0.1 and that live elsewhere now: module → name → home.
MOVED_NAMES: dict[str, dict[str, str]] = {
    "fleet": {name: "physics.figures" for name in ("axle_loads", "stability_number", "BUMP_OMEGA",
                                                   "STABILITY_BOUND", "STABILITY_WARN")},
}


def moved_name(module: str, name: str):
    """``module``'s old name ``name`` from its new home (for a module's ``__getattr__``)."""
    home = MOVED_NAMES.get(module.rpartition(".")[2], {}).get(name)
    if home is None:
        raise AttributeError(f"module {module!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{PACKAGE}.{home}"), name)


class OldModule(types.ModuleType):
    """An old module path: its attributes are those of its new homes (read and written there)."""

    def __init__(self, name: str, homes: tuple[str, ...]):
        super().__init__(name)
        object.__setattr__(self, "homes", [f"{PACKAGE}.{h}" for h in homes])

    def _home_of(self, attr: str):
        for home in self.homes:
            module = importlib.import_module(home)
            if hasattr(module, attr):
                return module
        return None

    def __getattr__(self, attr: str):
        module = self._home_of(attr)
        if module is None:
            raise AttributeError(f"module {self.__name__!r} (now {self.homes[0]}) has no attribute {attr!r}")
        return getattr(module, attr)

    def __setattr__(self, attr: str, value) -> None:
        if attr.startswith("__"):  # the import system's own (__spec__, __loader__, ...)
            object.__setattr__(self, attr, value)
            return
        setattr(self._home_of(attr) or importlib.import_module(self.homes[0]), attr, value)

    def __delattr__(self, attr: str) -> None:
        delattr(self._home_of(attr) or importlib.import_module(self.homes[0]), attr)

    @property
    def __dict__(self):
        """The homes' namespaces (what vars() and tools such as pytest's monkeypatch read)."""
        return ChainMap(*(vars(importlib.import_module(h)) for h in self.homes))

    def __dir__(self):
        return sorted({n for h in self.homes for n in dir(importlib.import_module(h))})


class OldModuleLoader:
    """The loader of an old module path (importlib's Loader protocol)."""

    def __init__(self, homes: tuple[str, ...]):
        self.homes = homes

    def create_module(self, spec):
        return OldModule(spec.name, self.homes)

    def exec_module(self, module) -> None:
        """Nothing to run: the new modules run when first read."""

    def get_code(self, fullname):
        """For ``python -m bitshox_ti.OLD``: code that runs the main new module as ``__main__``
        (under its own name, so that its relative imports resolve)."""
        target = f"{PACKAGE}.{self.homes[0]}"
        return compile(f"import runpy\nrunpy.run_module({target!r}, run_name='__main__', alter_sys=True)\n",
                       f"<{fullname}: {target}>", "exec")

    def is_package(self, fullname) -> bool:
        return False


class OldModuleFinder:
    """Finds ``bitshox_ti.OLD`` for each OLD in MOVED (importlib's MetaPathFinder protocol)."""

    def find_spec(self, fullname, path=None, target=None):
        package, _, name = fullname.rpartition(".")
        if package != PACKAGE or name not in MOVED:
            return None
        return importlib.machinery.ModuleSpec(fullname, OldModuleLoader(MOVED[name]))


def install() -> None:
    """Put the finder on sys.meta_path (once)."""
    if not any(isinstance(f, OldModuleFinder) for f in sys.meta_path):
        sys.meta_path.append(OldModuleFinder())
