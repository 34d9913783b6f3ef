"""The one atomic writer: every file of a job is written, or none is.

Each file's bytes go to a temporary name beside it first; only when all of them are on
disk are they renamed over their targets. If a rename fails part-way, the targets
already replaced are put back as they were (restored from a backup, or removed when
they did not exist before), so a failed job never leaves a mix of old and new outputs.
"""

from __future__ import annotations

import errno
import os
from pathlib import Path

__all__ = ["write_all", "write_bytes", "write_text"]


def _sibling(path: Path, tag: str) -> Path:
    return path.with_name(f".{path.name}.{tag}{os.getpid()}")


def write_all(files: dict) -> list[Path]:
    """Write ``{path: bytes}`` all or nothing; returns the paths in the given order.

    Parent directories are created. On any error nothing new is left behind and files
    that existed before keep their old content.
    """
    items = [(Path(p), bytes(data)) for p, data in files.items()]
    staged: list[tuple[Path, Path]] = []
    made_dirs: list[Path] = []
    done: list[tuple[Path, Path | None]] = []  # (target, backup or None if it did not exist)
    try:
        for path, data in items:
            if path.is_dir():
                raise IsADirectoryError(errno.EISDIR, "is a directory, not a file", str(path))
            for d in reversed(path.parents):
                if not d.exists():
                    d.mkdir()
                    made_dirs.append(d)
            tmp = _sibling(path, "tmp")
            with open(tmp, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
            staged.append((tmp, path))
        for tmp, path in staged:
            backup = None
            if path.exists():
                backup = _sibling(path, "bak")
                os.replace(path, backup)
            try:
                os.replace(tmp, path)
            except BaseException:
                if backup is not None:
                    os.replace(backup, path)
                raise
            done.append((path, backup))
    except BaseException:
        for path, backup in reversed(done):
            if backup is not None:
                os.replace(backup, path)
            else:
                path.unlink(missing_ok=True)
        for tmp, _ in staged:
            tmp.unlink(missing_ok=True)
        for d in reversed(made_dirs):
            try:
                d.rmdir()
            except OSError:
                pass
        raise
    for _, backup in done:
        if backup is not None:
            backup.unlink(missing_ok=True)
    return [p for p, _ in items]


def write_bytes(path, data: bytes) -> Path:
    """Write one file atomically (see :func:`write_all`)."""
    return write_all({Path(path): data})[0]


def write_text(path, text: str) -> Path:
    """Write one UTF-8 text file atomically (see :func:`write_all`)."""
    return write_bytes(path, text.encode("utf-8"))
