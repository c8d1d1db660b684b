"""The versioned JSON-lines episode format, written atomically and read with line-numbered errors.

Line 1 is a header ``{"format": "marl_restore.episode", "version": N, ...}``; every further line
is one record with a ``"type"`` (``event``, ``decision`` or ``summary``). A file is written to a
temporary name and renamed when complete, so a partial file never looks complete; a reader
refuses a file without its final ``summary`` line as truncated.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Iterable

from .._atomic import atomic_open

__all__ = ["FORMAT", "VERSION", "ReplayFormatError", "write_episode", "read_episode"]

FORMAT = "marl_restore.episode"
VERSION = 1


class ReplayFormatError(ValueError):
    """A replay file is corrupt, truncated or of an unknown version (the message names the line)."""


def _clean(obj):
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if hasattr(obj, "item") and callable(obj.item):  # numpy scalars
        return _clean(obj.item())
    return obj


def write_episode(path: str | Path, header: dict, records: Iterable[dict], summary: dict) -> Path:
    """Write header, records and summary to ``path`` atomically (temp file, then rename)."""
    path = Path(path)
    with atomic_open(path, "w", encoding="utf-8") as fh:
        fh.write(json.dumps(_clean({"format": FORMAT, "version": VERSION, **header})) + "\n")
        for rec in records:
            fh.write(json.dumps(_clean(rec)) + "\n")
        fh.write(json.dumps(_clean({"type": "summary", **summary})) + "\n")
    return path


def read_episode(path: str | Path) -> tuple[dict, list[dict], dict]:
    """Read a file written by :func:`write_episode`: ``(header, records, summary)``."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"replay file {path} does not exist")
    header, records, summary = None, [], None
    with path.open("rb") as fh:
        for n, raw in enumerate(fh, start=1):
            if n == 1 and raw[:2] == b"\x1f\x8b":
                raise ReplayFormatError(f"{path}, line 1: a gzip-compressed file; decompress it first "
                                        f"(gunzip) to get the .jsonl replay")
            try:
                line = raw.decode("utf-8")
            except UnicodeDecodeError as exc:
                raise ReplayFormatError(f"{path}, line {n}: not UTF-8 text (byte {raw[exc.start]:#04x} at column "
                                        f"{exc.start + 1})") from None
            if not line.strip():
                continue
            if summary is not None:
                raise ReplayFormatError(f"{path}, line {n}: data after the summary line")
            try:
                rec = json.loads(line)
            except json.JSONDecodeError as exc:
                raise ReplayFormatError(f"{path}, line {n}: not valid JSON ({exc.msg} at column {exc.colno})") from None
            if not isinstance(rec, dict):
                raise ReplayFormatError(f"{path}, line {n}: a record must be a JSON object")
            if header is None:
                if rec.get("format") != FORMAT:
                    raise ReplayFormatError(f"{path}, line {n}: not a {FORMAT} file (format={rec.get('format')!r})")
                if rec.get("version") != VERSION:
                    raise ReplayFormatError(f"{path}, line {n}: format version {rec.get('version')!r} is not "
                                            f"supported (this library reads version {VERSION})")
                header = rec
            elif rec.get("type") == "summary":
                summary = rec
            elif rec.get("type") in ("event", "decision"):
                records.append(rec)
            else:
                raise ReplayFormatError(f"{path}, line {n}: unknown record type {rec.get('type')!r}")
    if header is None:
        raise ReplayFormatError(f"{path}, line 1: empty file")
    if summary is None:
        raise ReplayFormatError(f"{path}, line {n + 1}: truncated: the final summary line is missing")
    return header, records, summary
