"""The Taichi runtime: initialised once per process, quietly, with the offline cache on.

Taichi prints a banner when it is imported and a line when it starts; a library must not, so the
banner is switched off before the import and the start-up line is swallowed.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import io
import os

os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "0")
os.environ.setdefault("TI_LOG_LEVEL", "warn")

import taichi as ti  # noqa: E402  (the environment variable above must be set first)

_threads: int | None = None
_initialised = False


def _memoise_source_positions() -> None:
    """Taichi formats a source excerpt (a few lines, wrapped, with a ^^^ marker) for every AST node
    it transforms, for its error messages and debug info, and again each time a ti.func is
    inlined or a static loop unrolled: most of a kernel's Python-side compile time (~2 s of the
    classic lane kernel's), spent on every process start even when the offline cache holds the
    compiled kernel. The excerpt depends only on the function's file, offset, name and indent and
    on the node's position and source lines, so it is memoised on exactly those: the same strings,
    each made once. Taichi 1.7's ASTTransformerContext.get_pos_info (the version is pinned); left
    alone if it is not there."""
    try:
        from taichi.lang.ast.ast_transformer_utils import ASTTransformerContext
    except ImportError:
        return
    original = getattr(ASTTransformerContext, "get_pos_info", None)
    if original is None or getattr(original, "_bitshox_memoised", False):
        return
    cache: dict = {}

    def get_pos_info(self, node):
        body = getattr(node, "body", None)
        first = body[0].lineno if isinstance(body, list) and body and hasattr(body[0], "lineno") else None
        end = max(node.lineno, node.end_lineno or node.lineno, first or 0)
        key = (self.file, self.lineno_offset, self.func.func.__name__, self.indent, type(node).__name__,
               node.lineno, node.end_lineno, node.col_offset, node.end_col_offset, first,
               tuple(self.src[node.lineno - 1:end]))
        info = cache.get(key)
        if info is None:
            info = cache[key] = original(self, node)
        return info

    get_pos_info._bitshox_memoised = True
    ASTTransformerContext.get_pos_info = get_pos_info


_memoise_source_positions()


def _memoise_function_sources() -> None:
    """Taichi reads a ti.func's source back from its file (inspect's getsourcefile and
    getsourcelines) every time the function is inlined: ~1,800 times for the sim lane kernel, ~1 s
    of every process start even when the offline cache holds the compiled kernel. A function's
    source does not change within a process, so both are memoised per function object (the lines
    as a fresh list each time, as inspect returns them). Taichi 1.7's kernel_impl module (the
    version is pinned); left alone if its names are not there."""
    try:
        from taichi.lang import kernel_impl
    except ImportError:
        return
    for name in ("getsourcefile", "getsourcelines"):
        original = getattr(kernel_impl, name, None)
        if original is None or getattr(original, "_bitshox_memoised", False):
            continue
        setattr(kernel_impl, name, _memoised_per_function(original))


def _memoised_per_function(original):
    cache: dict = {}

    def memoised(func):
        try:
            hit = cache.get(func)
        except TypeError:  # not hashable: as Taichi would
            return original(func)
        if hit is None:
            hit = cache[func] = original(func)
        if isinstance(hit, tuple):  # getsourcelines: (lines, first line number)
            return list(hit[0]), hit[1]
        return hit

    memoised._bitshox_memoised = True
    return memoised


_memoise_function_sources()


def init(threads: int | None = None) -> None:
    """Initialise Taichi on the CPU (idempotent; called implicitly on first use).

    threads: CPU threads for parallel loops; None uses all cores. Asking for a different thread
    count after initialisation is an error, since Taichi cannot change it within a process.
    """
    global _initialised, _threads
    if threads is not None and (not isinstance(threads, int) or isinstance(threads, bool) or threads < 1):
        raise ValueError(f"threads={threads!r}: must be a positive integer or None (all cores)")
    if _initialised:
        if threads is not None and threads != _threads:
            raise RuntimeError(
                f"bitshox_ti is already initialised with threads={_threads}; "
                f"threads={threads} needs a new process"
            )
        return
    kwargs = {}
    if threads is not None:
        kwargs["cpu_max_num_threads"] = threads
    with contextlib.redirect_stdout(io.StringIO()), _floating_point_environment_kept():
        ti.init(
            arch=ti.cpu,
            default_fp=ti.f32,
            default_ip=ti.i32,
            offline_cache=True,
            fast_math=True,
            **kwargs,
        )
    _threads = threads
    _initialised = True


@contextlib.contextmanager
def _floating_point_environment_kept():
    """ti.init switches the calling thread to flush-to-zero, which would make host float maths
    (even float("2.2e-309")) flush subnormals; restore the C floating-point environment after it."""
    try:
        libm = ctypes.CDLL(ctypes.util.find_library("m") or "libm.so.6")
        env = ctypes.create_string_buffer(256)  # larger than any platform's fenv_t
        saved = libm.fegetenv(env) == 0
    except (OSError, AttributeError):
        saved = False
    try:
        yield
    finally:
        if saved:
            libm.fesetenv(env)


def ensure_init() -> None:
    if not _initialised:
        init()
