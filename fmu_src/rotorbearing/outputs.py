"""Paths given on the command line: checked before any work, outputs written atomically.

* :func:`check_output_folder`, :func:`check_output_file`, :func:`check_input_folder` raise
  :class:`UsageError` (one line naming the option, the path and what is wrong) before the first
  second of work; the command line prints it and exits 2, as it does for data errors.
* :func:`atomic_write_text` and :func:`staged_output` write under a temporary name in the same
  folder and then ``os.replace`` it, so an interrupted run never leaves a half-written file, and a
  failed run leaves no new (empty) output folder behind.
"""
from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from pathlib import Path

__all__ = ["UsageError", "check_output_folder", "check_output_file", "check_input_folder", "atomic_write_text",
           "staged_output"]


class UsageError(ValueError):
    """A command-line path or option that cannot work (the message names option, value and reason)."""


def _nearest_existing(path: Path) -> Path:
    path = path.absolute()
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def _check_creatable(path: Path, option: str, what: str) -> None:
    """``path`` does not exist: its nearest existing ancestor must be a writable folder."""
    base = _nearest_existing(path)
    if not base.is_dir():
        raise UsageError(f"{option} {path}: cannot create the {what}: {base} is a file, not a folder")
    if not os.access(base, os.W_OK | os.X_OK):
        raise UsageError(f"{option} {path}: cannot create the {what}: {base} is not writable")


def check_output_folder(path, option: str = "--out") -> Path:
    """An output folder: an existing writable folder, or one that can be created (it is not created here)."""
    path = Path(path)
    if path.exists():
        if not path.is_dir():
            raise UsageError(f"{option} {path}: exists and is not a folder (give a folder for the outputs)")
        if not os.access(path, os.W_OK | os.X_OK):
            raise UsageError(f"{option} {path}: the folder is not writable")
    else:
        _check_creatable(path, option, "output folder")
    return path


def check_output_file(path, option: str = "--out") -> Path:
    """An output file: not a folder; an existing file must be writable, a new one creatable."""
    path = Path(path)
    if path.is_dir():
        raise UsageError(f"{option} {path}: is a folder, expected a file name")
    if path.exists():
        if not os.access(path, os.W_OK):
            raise UsageError(f"{option} {path}: the file is not writable")
    else:
        _check_creatable(path, option, "file")
    return path


def check_input_folder(path, option: str = "--data") -> Path:
    """An input folder that must exist."""
    path = Path(path)
    if not path.exists():
        raise UsageError(f"{option} {path}: no such folder")
    if not path.is_dir():
        raise UsageError(f"{option} {path}: is a file, expected a measurement folder")
    return path


def atomic_write_text(path, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file in the same folder and ``os.replace``."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return path


def _publish(staging: Path, out: Path, last: tuple) -> None:
    """Move every file of ``staging`` to the same place under ``out`` (``last`` names go last)."""
    files = [p for p in staging.rglob("*") if p.is_file()]
    files.sort(key=lambda p: (p.relative_to(staging).as_posix() in last, str(p)))
    for src in files:
        dst = out / src.relative_to(staging)
        dst.parent.mkdir(parents=True, exist_ok=True)
        os.replace(src, dst)


@contextlib.contextmanager
def staged_output(out_dir, last=("report.md", "summary.json")):
    """Yield a temporary folder beside ``out_dir``; on success move its files into ``out_dir``.

    Each file is replaced atomically and the names in ``last`` are moved last, so ``out_dir``
    never holds a report without the figures it refers to. On an exception (or Ctrl-C) the
    temporary folder is removed and ``out_dir`` is untouched (and not created if it was absent).
    """
    out = Path(out_dir)
    # in the nearest existing folder (same file system, so os.replace works; nothing new is created)
    staging = Path(tempfile.mkdtemp(dir=_nearest_existing(out.parent), prefix=f".{out.name}.partial-"))
    try:
        yield staging
        out.mkdir(parents=True, exist_ok=True)
        _publish(staging, out, tuple(last))
    finally:
        shutil.rmtree(staging, ignore_errors=True)
