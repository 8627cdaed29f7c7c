"""Crash-safe result files (tabletop.io): atomic replaces keep the umask's permissions."""

import os
import stat

import numpy as np
import pytest

from tabletop.io import CsvAppender, atomic_save_npz, atomic_write_json, atomic_write_text


def _mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


@pytest.fixture
def umask():
    """Set the process umask for one test and restore it afterwards."""
    old = os.umask(0o022)
    os.umask(old)
    yield lambda mask: os.umask(mask)
    os.umask(old)


@pytest.mark.parametrize("mask", [0o022, 0o002, 0o077], ids=["022", "002", "077"])
def test_atomic_files_get_the_umask_permissions_of_any_other_file(tmp_path, umask, mask):
    umask(mask)
    atomic_write_json(tmp_path / "summary.json", {"a": 1})
    atomic_save_npz(tmp_path / "heightmaps.npz", final=np.zeros((2, 2)))
    atomic_write_text(tmp_path / "note.txt", "x")
    log = CsvAppender(tmp_path / "metrics.csv", ["step"])
    log.close()
    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    assert _mode(plain) == 0o666 & ~mask
    for name in ("summary.json", "heightmaps.npz", "note.txt", "metrics.csv"):
        assert _mode(tmp_path / name) == _mode(plain), name


def test_atomic_replace_leaves_no_temporary_and_keeps_the_old_file_on_error(tmp_path, monkeypatch):
    target = tmp_path / "summary.json"
    atomic_write_json(target, {"run": 1})
    atomic_write_json(target, {"run": 2})
    assert '"run": 2' in target.read_text()

    def crash(src, dst):
        raise OSError("disk gone")

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(OSError, match="disk gone"):
        atomic_write_json(target, {"run": 3})
    assert '"run": 2' in target.read_text()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.json"]
