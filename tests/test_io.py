"""Atomic writers: content lands whole, nothing is left behind on failure, modes follow the umask."""

from __future__ import annotations

import os

import numpy as np
import pytest

from sourceseek.io import atomic_save_npz, atomic_write_json, atomic_write_text, atomic_write_with, read_json_or_none


def test_files_are_complete_and_have_ordinary_permissions(tmp_path):
    mask = os.umask(0)
    os.umask(mask)
    p = atomic_write_text(tmp_path / "a.txt", "hello")
    assert p.read_text() == "hello"
    assert (p.stat().st_mode & 0o777) == (0o666 & ~mask)  # not mkstemp's 0600
    atomic_write_json(tmp_path / "b.json", {"x": np.float64(1.5), "nan": float("nan"), "arr": np.arange(2)})
    assert read_json_or_none(tmp_path / "b.json") == {"x": 1.5, "nan": None, "arr": [0, 1]}
    atomic_save_npz(tmp_path / "c.npz", a=np.ones(3))
    assert np.load(tmp_path / "c.npz")["a"].sum() == 3


def test_a_failing_writer_leaves_the_old_file_and_no_temporary(tmp_path):
    target = atomic_write_text(tmp_path / "r.json", '{"ok": 1}')

    def broken(tmp):
        tmp.write_text('{"half": ')
        raise RuntimeError("killed half-way")

    with pytest.raises(RuntimeError):
        atomic_write_with(target, broken)
    assert read_json_or_none(target) == {"ok": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["r.json"]
    assert read_json_or_none(tmp_path / "missing.json") is None
