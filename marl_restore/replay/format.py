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

__all__ = ["FORMAT", "VERSION", "ReplayFormatError", "write_episode", "read_episode", "check_header", "HEADER_FIELDS"]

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
    with path.open("rb") as fh:
        if fh.read(2) == b"\x1f\x8b":
            raise ReplayFormatError(f"{path}, line 1: the file is gzip-compressed; decompress it first (gunzip)")
    header, records, summary, n = _read_lines(path)
    if header is None:
        raise ReplayFormatError(f"{path}, line 1: empty file")
    if summary is None:
        raise ReplayFormatError(f"{path}, line {n + 1}: truncated: the final summary line is missing")
    _check_types(path, records, summary)
    return header, records, summary


#: header fields a replay needs, with their JSON types
HEADER_FIELDS = {"feeder": str, "family": str, "scenario_seed": int, "n_crews": int, "total_kw": (int, float),
                 "load_multiplier": list, "component_names": list}


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def check_header(path: str | Path, header: dict) -> None:
    """Raise ``ReplayFormatError`` unless an episode header has every field of :data:`HEADER_FIELDS`."""
    number = _number
    for key, typ in HEADER_FIELDS.items():
        if key not in header:
            raise ReplayFormatError(f"{path}, line 1: the header lacks {key!r}")
        ok = number(header[key]) if typ == (int, float) else isinstance(header[key], typ) and not isinstance(
            header[key], bool)
        if not ok:
            raise ReplayFormatError(f"{path}, line 1: header {key!r} = {header[key]!r} must be a {getattr(typ, '__name__', 'number')}")
    if not all(number(v) for v in header["load_multiplier"]):
        raise ReplayFormatError(f"{path}, line 1: header 'load_multiplier' must hold numbers")


def _check_types(path: Path, records: list[dict], summary: dict) -> None:
    number = _number
    for i, rec in enumerate(records, start=2):
        if not number(rec.get("t_h")):
            raise ReplayFormatError(f"{path}, line {i}: 't_h' = {rec.get('t_h')!r} must be a number")
        if rec["type"] == "event" and not isinstance(rec.get("event"), str):
            raise ReplayFormatError(f"{path}, line {i}: an event record needs a string 'event'")
        if rec["type"] == "decision" and not (isinstance(rec.get("crew"), str) and isinstance(rec.get("action"), int)):
            raise ReplayFormatError(f"{path}, line {i}: a decision record needs a string 'crew' and an integer 'action'")
        for key in ("served_kw", "travel_km", "reward_since_last"):
            if key in rec and rec[key] is not None and not number(rec[key]):
                raise ReplayFormatError(f"{path}, line {i}: {key!r} = {rec[key]!r} must be a number")
    for key, v in summary.items():
        if key in ("ens_mwh", "crit_t95_min", "travel_km", "hours") and v is not None and not number(v):
            raise ReplayFormatError(f"{path}: summary {key!r} = {v!r} must be a number")


def _read_lines(path: Path) -> tuple[dict | None, list[dict], dict | None, int]:
    header, records, summary, n = None, [], None, 0
    with path.open("rb") as fh:
        for n, raw in enumerate(fh, start=1):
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
    return header, records, summary, n
