"""Data files in and outputs out (bitshox_ti.base.files): one-line errors that name the file, and
outputs that appear complete or not at all."""

import json
import math
import os

import numpy as np
import pytest

from bitshox_ti.base import files


def test_read_toml_errors_name_the_file(tmp_path):
    with pytest.raises(ValueError, match=r"nope.toml: car file not found"):
        files.read_toml(tmp_path / "nope.toml", "car file")
    with pytest.raises(ValueError, match=r": is a folder, not a car file"):
        files.read_toml(tmp_path, "car file")
    bad = tmp_path / "bad.toml"
    bad.write_text("mass = = 3\n")
    with pytest.raises(ValueError, match=r"bad.toml: not valid TOML"):
        files.read_toml(bad, "car file")
    latin = tmp_path / "latin.toml"
    latin.write_bytes(b'name = "caf\xe9"\n')
    with pytest.raises(ValueError, match=r"latin.toml: not valid TOML: not UTF-8 text \(byte 0xe9 at offset 11\)"):
        files.read_toml(latin, "car file")
    ok = tmp_path / "ok.toml"
    ok.write_text('mass = 1200.0\nname = "x"\n')
    assert files.read_toml(ok, "car file") == {"mass": 1200.0, "name": "x"}


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="FIFOs are a POSIX thing")
def test_a_fifo_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "pipe.toml"
    os.mkfifo(fifo)
    with pytest.raises(ValueError, match=r"pipe.toml: not a regular file, so not a stage file"):
        files.read_toml(fifo, "stage file")


def test_read_npz_reads_arrays_and_refuses_what_is_not_an_archive(tmp_path):
    path = tmp_path / "a.npz"
    np.savez(path, x=np.arange(3), y=np.ones((2, 2)))
    got = files.read_npz(path, "checkpoint")
    assert set(got) == {"x", "y"} and np.array_equal(got["x"], np.arange(3))
    single = tmp_path / "b.npy"
    np.save(single, np.arange(3))
    with pytest.raises(ValueError, match=r"b.npy: not a Bit Shox checkpoint \(.npz\): a single .npy array"):
        files.read_npz(single, "checkpoint")
    junk = tmp_path / "c.npz"
    junk.write_bytes(b"PK\x03\x04 not really a zip")
    with pytest.raises(ValueError, match=r"c.npz: not a Bit Shox checkpoint"):
        files.read_npz(junk, "checkpoint")
    pickled = tmp_path / "d.npz"
    np.savez(pickled, o=np.array([{"a": 1}], dtype=object))
    with pytest.raises(ValueError, match=r"d.npz: not a Bit Shox checkpoint"):
        files.read_npz(pickled, "checkpoint")  # data only: no pickles


def test_read_npz_size_limit_is_checked_before_loading(tmp_path, monkeypatch):
    path = tmp_path / "big.npz"
    np.savez(path, x=np.zeros(1000))
    monkeypatch.setattr(files, "MAX_NPZ_BYTES", 100)
    with pytest.raises(ValueError, match=r"would take \d+ bytes; the limit is 100"):
        files.read_npz(path, "checkpoint")


def test_write_atomic_leaves_the_old_file_when_writing_fails(tmp_path):
    out = tmp_path / "run.json"
    out.write_text("old")

    def fail(tmp):
        tmp.write_text("half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        files.write_atomic(out, fail)
    assert out.read_text() == "old" and not files.part_path(out).exists()  # no half-written file left
    files.write_atomic(out, lambda tmp: tmp.write_text("new"))
    assert out.read_text() == "new" and not files.part_path(out).exists()


def test_write_json_refuses_nan_and_keeps_what_was_there(tmp_path):
    out = tmp_path / "s.json"
    files.write_json(out, {"a": 1.5, "b": [1, 2]})
    assert json.loads(out.read_text()) == {"a": 1.5, "b": [1, 2]}
    with pytest.raises(ValueError):
        files.write_json(out, {"a": math.nan})
    assert json.loads(out.read_text()) == {"a": 1.5, "b": [1, 2]}
    assert files.part_path(out).name == "s.json.part"
