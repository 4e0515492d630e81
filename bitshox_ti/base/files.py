"""Reading data files with clear errors, and writing outputs that appear complete or not at all."""

from __future__ import annotations

import json
import os
import stat
import tomllib
import zipfile
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

# Largest .npz accepted (uncompressed, all arrays): a checkpoint of 10,000 cars on the largest
# terrain is ~0.2 GiB. Checked from the archive's directory before anything is decompressed.
MAX_NPZ_BYTES = 4 << 30


def open_data_file(path: Path, what: str) -> BinaryIO:
    """Open a data file for reading (binary); ValueError names the file when it is missing, a
    folder, not a regular file (a FIFO or device, which could block forever) or unreadable."""
    try:
        # O_NONBLOCK: opening a FIFO does not wait for a writer; it is refused just below.
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0))
    except FileNotFoundError:
        raise ValueError(f"{path}: {what} not found") from None
    except IsADirectoryError:
        raise ValueError(f"{path}: is a folder, not a {what}") from None
    except ValueError:  # an embedded NUL character
        raise ValueError(f"{str(path)!r}: not a valid file name (it contains a NUL character)") from None
    except OSError as e:
        raise ValueError(f"{path}: cannot read the {what}: {e.strerror or e}") from None
    try:
        mode = os.fstat(fd).st_mode
        if stat.S_ISDIR(mode):
            raise ValueError(f"{path}: is a folder, not a {what}")
        if not stat.S_ISREG(mode):
            raise ValueError(f"{path}: not a regular file, so not a {what}")
        if hasattr(os, "set_blocking"):
            os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_toml(path: Path, what: str) -> dict[str, Any]:
    """Parse a TOML file; ValueError names the file (``what``: e.g. "car file")."""
    with open_data_file(path, what) as fh:
        try:
            data = fh.read()
        except OSError as e:
            raise ValueError(f"{path}: cannot read the {what}: {e.strerror or e}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ValueError(f"{path}: not valid TOML: not UTF-8 text (byte 0x{data[e.start]:02x} at offset {e.start})") from None
    try:
        return tomllib.loads(text)
    except ValueError as e:  # TOMLDecodeError, or an integer too long to convert
        raise ValueError(f"{path}: not valid TOML: {e}") from None
    except RecursionError:
        raise ValueError(f"{path}: not valid TOML: arrays or tables nested too deeply") from None


def read_npz(path: str | Path, what: str) -> dict[str, np.ndarray]:
    """All arrays of a .npz file (no pickles: data only); ValueError names the file."""

    path = Path(path)
    with open_data_file(path, what) as fh:
        try:
            data = np.load(fh, allow_pickle=False)
            if not isinstance(data, np.lib.npyio.NpzFile):
                raise ValueError("a single .npy array, not an .npz archive of named arrays")
            with data:
                size = sum(info.file_size for info in data.zip.infolist())
                if size > MAX_NPZ_BYTES:
                    raise ValueError(f"its arrays would take {size} bytes; the limit is {MAX_NPZ_BYTES}")
                return {key: data[key] for key in data.files}
        except MemoryError:
            raise ValueError(f"{path}: not a Bit Shox {what} (.npz): an array too large to load") from None
        except (OSError, ValueError, EOFError, zipfile.BadZipFile, zipfile.LargeZipFile, zlib.error,
                NotImplementedError, KeyError, RuntimeError) as e:  # RuntimeError: an "encrypted" member
            raise ValueError(f"{path}: not a Bit Shox {what} (.npz): {e}") from None


def part_path(path: Path) -> Path:
    """The temporary name an output is written under before it is renamed into place."""
    return path.with_name(path.name + ".part")


def write_atomic(path: str | Path, write: Callable[[Path], None]) -> None:
    """Call ``write(tmp)`` on a temporary name beside ``path``, then rename it to ``path``. If the
    writing fails, the temporary file is removed and ``path`` is left as it was."""
    path = Path(path)
    tmp = part_path(path)
    try:
        write(tmp)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, path)


def write_json(path: str | Path, data: dict) -> None:
    """Write JSON atomically (temporary file, then rename); NaN and infinities are refused."""
    text = json.dumps(data, indent=2, allow_nan=False) + "\n"
    write_atomic(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))
