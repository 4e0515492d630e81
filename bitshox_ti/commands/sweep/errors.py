"""How a sweep fails: :class:`SweepError` (it could not finish), and the one-line error of an
optional package that is missing (``need``, naming the extra to install)."""

from __future__ import annotations

import importlib

EXTRA_HINT = "pip install 'bitshox_ti[sweep]'"


class SweepError(RuntimeError):
    """A sweep could not finish (e.g. Ray gave up on a batch); the rows that finished are saved."""


def need(module: str, what: str, alternative: str = ""):
    """The optional ``module`` (SciPy, cma, matplotlib), or a ValueError saying which extra brings it."""
    try:
        return importlib.import_module(module)
    except ImportError:
        raise ValueError(f"{what} needs {module}: {EXTRA_HINT}{alternative}") from None
