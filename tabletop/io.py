"""Crash-safe file output: atomic replaces for whole files, flushed appends for logs."""

from __future__ import annotations

import csv
import io
import json
import os
import secrets
from pathlib import Path

import numpy as np

__all__ = ["atomic_write_bytes", "atomic_write_text", "atomic_write_json", "atomic_save_npz", "CsvAppender"]


def atomic_write_bytes(path, data: bytes, before_replace=None) -> None:
    """Write ``data`` to ``path`` via a temporary file in the same folder and ``os.replace``: a reader
    (or a crash) sees either the old file or the whole new one, never a half-written one.

    The file gets the permissions of any file the process creates (0666 less the umask), not the
    0600 of ``tempfile.mkstemp``: a teammate, or a cluster job under another user, reads it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = _create_temporary(path)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        if before_replace is not None:  # tests: an interruption between the write and the rename
            before_replace()
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def _create_temporary(path: Path) -> tuple[int, Path]:
    """A new, exclusively created ``.<name>.<random>.tmp`` beside ``path``, mode 0666 & ~umask."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0)
    while True:
        tmp = path.with_name(f".{path.name}.{secrets.token_hex(6)}.tmp")
        try:
            return os.open(tmp, flags, 0o666), tmp
        except FileExistsError:
            continue


def atomic_write_text(path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path, obj) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True, default=_json_default) + "\n")


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def atomic_save_npz(path, **arrays) -> None:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())


class CsvAppender:
    """A CSV log written row by row: the header on creation, each row flushed and fsynced, so an
    interrupted run keeps every finished row (a crash can at worst lose the row being written)."""

    def __init__(self, path, header: list[str]):
        self.path = Path(path)
        self.header = list(header)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "w", newline="", encoding="utf-8")
        self._w = csv.writer(self._f)
        self._w.writerow(self.header)
        self._sync()

    @classmethod
    def resume(cls, path, header: list[str], rows: int) -> "CsvAppender":
        """Reopen a log to go on after ``rows`` data rows: the file is cut back to its header and
        those rows (atomically), and appends follow. Raises ``ValueError`` when it holds another
        header or fewer rows."""
        path = Path(path)
        with open(path, encoding="utf-8", newline="") as f:  # the csv module's \r\n kept as written
            lines = f.read().splitlines(keepends=True)
        if not lines or lines[0].rstrip("\r\n").split(",") != list(header) or len(lines) - 1 < rows:
            raise ValueError(f"{path}: not the log of {rows} rows under the header {','.join(header)}")
        atomic_write_text(path, "".join(lines[: rows + 1]))
        self = cls.__new__(cls)
        self.path, self.header = path, list(header)
        self._f = open(path, "a", newline="", encoding="utf-8")
        self._w = csv.writer(self._f)
        return self

    def append(self, row: dict) -> None:
        self._w.writerow([_fmt(row[k]) for k in self.header])
        self._sync()

    def _sync(self) -> None:
        self._f.flush()
        os.fsync(self._f.fileno())

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()


def _fmt(v) -> str:
    if isinstance(v, (float, np.floating)):
        return repr(round(float(v), 9))
    return str(v)
