"""Reading a feeder folder: CSV parsing with errors that name the file, the row and the problem.

A feeder folder holds the CSVs documented in ``docs/feeder_format.md``. This module only
parses and checks single files; :mod:`marl_restore.grid.feeder` assembles them.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

__all__ = ["FeederFormatError", "Table", "read_table", "MAX_FILE_BYTES"]

#: the largest feeder file read (the IEEE 8500 lines are about 1 MB)
MAX_FILE_BYTES = 64 * 2**20


class FeederFormatError(ValueError):
    """A feeder folder is malformed.

    Attributes:
        file: the offending file (path as given).
        row: 1-based data row (the header is row 0), or ``None`` for file-level problems.
        problem: what is wrong and, where possible, what would be right.
    """

    def __init__(self, file: str | Path, row: int | None, problem: str):
        self.file = str(file)
        self.row = row
        self.problem = problem
        where = f"{self.file}" + (f", row {row}" if row is not None else "")
        super().__init__(f"{where}: {problem}")

    def __reduce__(self):  # picklable: worker processes send it back to the parent whole
        return (type(self), (self.file, self.row, self.problem))


@dataclass
class Table:
    """Rows of one CSV file, each a dict, with the path kept for error messages."""

    path: Path
    rows: list[dict[str, str]]

    def __iter__(self):
        return iter(enumerate(self.rows, start=1))

    def __len__(self) -> int:
        return len(self.rows)

    def error(self, row: int | None, problem: str) -> FeederFormatError:
        return FeederFormatError(self.path, row, problem)

    def float(self, row: int, rec: dict[str, str], col: str, default: float | None = None) -> float:
        """Parse a numeric cell; an empty cell gives ``default`` or an error if there is none."""
        raw = (rec.get(col) or "").strip()
        if raw == "":
            if default is not None:
                return default
            raise self.error(row, f"column '{col}' is empty; a number is required")
        try:
            value = float(raw)
        except ValueError:
            raise self.error(row, f"column '{col}' = {raw!r} is not a number") from None
        if value != value or value in (float("inf"), float("-inf")):
            raise self.error(row, f"column '{col}' = {raw!r} must be finite")
        return value

    def int(self, row: int, rec: dict[str, str], col: str, default: int | None = None) -> int:
        value = self.float(row, rec, col, None if default is None else float(default))
        if value != int(value):
            raise self.error(row, f"column '{col}' = {rec.get(col)!r} must be an integer")
        return int(value)

    def bool(self, row: int, rec: dict[str, str], col: str, default: bool | None = None) -> bool:
        raw = (rec.get(col) or "").strip().lower()
        if raw == "" and default is not None:
            return default
        if raw in ("true", "yes", "1", "y"):
            return True
        if raw in ("false", "no", "0", "n"):
            return False
        raise self.error(row, f"column '{col}' = {rec.get(col)!r} must be true or false")

    def text(self, row: int, rec: dict[str, str], col: str, allowed: Iterable[str] | None = None) -> str:
        raw = (rec.get(col) or "").strip()
        if raw == "":
            raise self.error(row, f"column '{col}' is empty")
        if allowed is not None:
            allowed = tuple(allowed)
            if raw not in allowed:
                raise self.error(row, f"column '{col}' = {raw!r} must be one of {', '.join(allowed)}")
        return raw

    def unique(self, col: str, key: Callable[[str], str] = str.lower) -> None:
        """Refuse duplicate values in ``col`` (OpenDSS names are case-insensitive)."""
        seen: dict[str, int] = {}
        for row, rec in self:
            name = key((rec.get(col) or "").strip())
            if name in seen:
                raise self.error(row, f"duplicate {col} {rec[col]!r} (first defined in row {seen[name]})")
            seen[name] = row


def read_table(folder: Path, name: str, required: Iterable[str], optional: bool = False) -> Table | None:
    """Read ``folder/name`` as a CSV with the given required columns.

    Returns ``None`` for a missing optional file; a missing required file or column is an error.
    """
    path = folder / name
    if not path.is_file():
        if optional:
            return None
        raise FeederFormatError(path, None, "required file is missing")
    if not path.resolve().is_relative_to(folder.resolve()):
        raise FeederFormatError(path, None, "is a link to a file outside the feeder folder; copy the file into the "
                                            "folder instead")
    if path.stat().st_size > MAX_FILE_BYTES:
        raise FeederFormatError(path, None, f"is {path.stat().st_size / 2**20:.0f} MiB; a feeder file may hold at most "
                                            f"{MAX_FILE_BYTES // 2**20} MiB")
    try:
        with path.open(newline="", encoding="utf-8-sig") as fh:
            reader = csv.DictReader(fh)
            header = reader.fieldnames or []
            rows = []
            for rec in reader:
                if None in rec:  # more cells than header columns (rows count as Table iterates them)
                    raise FeederFormatError(path, len(rows) + 1, "row has more cells than the header")
                rows.append({k.strip(): (v if v is not None else "") for k, v in rec.items()})
    except FeederFormatError:
        raise
    except UnicodeDecodeError as exc:
        raise FeederFormatError(path, None, f"not UTF-8 text ({exc.reason})") from None
    except ValueError as exc:  # NUL bytes and the like
        raise FeederFormatError(path, None, f"not a CSV text file ({exc})") from None
    except csv.Error as exc:
        raise FeederFormatError(path, None, f"not a CSV file ({exc})") from None
    header = [h.strip() for h in header]
    missing = [c for c in required if c not in header]
    if missing:
        shown = ", ".join(header)
        shown = shown if len(shown) <= 200 else shown[:200] + " ..."
        raise FeederFormatError(path, 0, f"missing column(s) {', '.join(missing)}; header is {shown}")
    return Table(path, rows)
