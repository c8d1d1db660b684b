"""Writing files safely: atomically (a temporary file beside the target, then a rename), under safe names.

A reader never sees a partial file, and a failed write leaves the previous file untouched.
:func:`safe_name` turns labels (feeder names, methods, families) into file-name parts that
cannot leave the folder they are written in.
"""

from __future__ import annotations

import os
import re
import tempfile
from contextlib import contextmanager
from pathlib import Path

__all__ = ["atomic_open", "safe_name", "inside"]


@contextmanager
def atomic_open(path: str | Path, mode: str = "w", encoding: str | None = None):
    """Open a temporary file for writing; on success it replaces ``path`` (fsynced), else it is removed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, mode, encoding=encoding) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)  # mkstemp makes 0600; a finished file gets ordinary permissions
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def safe_name(part: str) -> str:
    """``part`` with every character outside ``[A-Za-z0-9_.+-]`` replaced by ``_`` and no leading dot."""
    out = re.sub(r"[^A-Za-z0-9_.+-]", "_", str(part)).lstrip(".")
    return out or "_"


def inside(folder: str | Path, name: str) -> Path:
    """``folder / name`` after checking that it stays inside ``folder`` (ValueError otherwise)."""
    folder = Path(folder)
    path = folder / name
    if not path.resolve().is_relative_to(folder.resolve()):
        raise ValueError(f"file name {name!r} would leave the folder {folder}")
    return path
