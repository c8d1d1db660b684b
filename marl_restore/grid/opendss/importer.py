"""Importing an OpenDSS circuit as a feeder folder.

:func:`import_dss` compiles a master file (plus optional extra files and a coordinates file),
reads the circuit, applies the decisions of :mod:`.tables`, checks that the normal state is
radial and connected, merges an optional *sidecar* folder of assumption files and returns the
tables; :func:`write_feeder_folder` writes them. The folder also gets ``opendss.csv``, which
records where the circuit came from, so that :func:`~marl_restore.grid.opendss.run_opendss` can
solve the same circuit later, and ``IMPORT.md``, the importer's notes.

``opendss.csv`` (``key,value``; paths relative to the folder holding the file, or absolute):

========================  =====================================================================
``master``                the master ``.dss`` file (required)
``redirect``              a file compiled after the master (any number of rows, in order),
                          e.g. the IEEE 8500 ``Fuses.DSS``
``buscoords``             a bus-coordinates file read after the master (``BusCoords`` command)
``keep_secondaries``      ``true`` keeps service transformers and secondary networks [false]
``layout``                ``error`` (refuse a circuit without coordinates) or ``tree`` [error]
``max_iterations``        ``Set MaxIterations`` for the snapshot solution [20]
========================  =====================================================================

A folder holding ``opendss.csv`` and none of the required tables (buses, branches, lines, loads) is an
*OpenDSS feeder folder*: ``load_feeder``
imports its circuit (cached) with the folder's own ``settings.csv``, ``critical_loads.csv``,
``depots.csv`` and ``protection.csv`` as the sidecar. The built-in ``ieee8500`` is one.
"""

from __future__ import annotations

import csv
import os
import shutil
from dataclasses import dataclass, field, replace
from pathlib import Path

from ..io import FeederFormatError, read_table
from .engine import _engine, compile_circuit, element_error
from .extract import read_circuit
from .tables import SIDECAR_FILES, FeederTables, build_tables

__all__ = ["DssSource", "import_dss", "write_feeder_folder", "read_source", "SOURCE_FILE", "IMPORTER_VERSION"]

SOURCE_FILE = "opendss.csv"
#: bump when the importer's output changes (it keys the import cache)
IMPORTER_VERSION = "1"


@dataclass(frozen=True)
class DssSource:
    """Where an OpenDSS feeder comes from and how it is imported.

    Attributes:
        master: the master ``.dss`` file.
        redirects: files compiled after the master, in order.
        buscoords: a bus-coordinates file read after them.
        keep_secondaries: keep service transformers and secondary networks (default: collapse them).
        layout: ``"error"`` refuses a circuit without coordinates, ``"tree"`` draws the radial tree.
        max_iterations: ``Set MaxIterations`` before the snapshot solution.
        sidecar: a folder whose assumption files (``settings.csv`` merged by key; ``critical_loads.csv``,
            ``depots.csv``, ``protection.csv`` replacing) complete the imported tables.
    """

    master: Path
    redirects: tuple[Path, ...] = ()
    buscoords: Path | None = None
    keep_secondaries: bool = False
    layout: str = "error"
    max_iterations: int = 20
    sidecar: Path | None = None

    def validate(self) -> "DssSource":
        if self.layout not in ("error", "tree"):
            raise ValueError(f"DssSource.layout = {self.layout!r} must be 'error' or 'tree'")
        if self.max_iterations < 1:
            raise ValueError(f"DssSource.max_iterations = {self.max_iterations} must be at least 1")
        return self

    def resolved(self) -> "DssSource":
        return replace(self, master=Path(self.master).resolve(),
                       redirects=tuple(Path(p).resolve() for p in self.redirects),
                       buscoords=Path(self.buscoords).resolve() if self.buscoords else None,
                       sidecar=Path(self.sidecar).resolve() if self.sidecar else None)


def read_source(folder: str | Path) -> DssSource:
    """The :class:`DssSource` of a folder's ``opendss.csv`` (its own folder is the sidecar)."""
    folder = Path(folder)
    tab = read_table(folder, SOURCE_FILE, ["key", "value"])
    values: dict[str, object] = {"redirects": []}
    known = ("master", "redirect", "buscoords", "keep_secondaries", "layout", "max_iterations")
    for row, rec in tab:
        key = tab.text(row, rec, "key").lower()
        if key not in known:
            continue  # informational rows (importer version, engine, ...)
        if key in ("master", "redirect", "buscoords"):
            path = Path(tab.text(row, rec, "value"))
            path = path if path.is_absolute() else (folder / path)
            if not path.is_file():
                raise tab.error(row, f"{key} file {str(path)!r} does not exist")
            if key == "redirect":
                values["redirects"].append(path.resolve())
            else:
                values[key] = path.resolve()
        elif key == "keep_secondaries":
            values[key] = tab.bool(row, rec, "value")
        elif key == "max_iterations":
            values[key] = tab.int(row, rec, "value")
        else:
            values[key] = tab.text(row, rec, "value", ("error", "tree"))
    if "master" not in values:
        raise tab.error(None, "no 'master' row: the OpenDSS master file is required")
    values["redirects"] = tuple(values["redirects"])
    return DssSource(sidecar=folder.resolve(), **values).validate()  # type: ignore[arg-type]


def import_dss(source: DssSource | str | Path, **options) -> FeederTables:
    """Compile and read an OpenDSS circuit into feeder-folder tables.

    Args:
        source: a :class:`DssSource` or the master file path (then ``options`` are
            :class:`DssSource` fields).

    Raises:
        FeederFormatError: the circuit does not compile (OpenDSS's message, file and line), has no
            source, is not radial or not connected in its normal state (the element and the file
            defining it named), or a sidecar file is malformed.
    """
    src = (source if isinstance(source, DssSource) else DssSource(Path(source), **options)).resolved().validate()
    cc = compile_circuit(src.master, src.redirects, src.buscoords, src.max_iterations)
    ckt = read_circuit(cc)
    tables = build_tables(ckt, keep_secondaries=src.keep_secondaries, layout=src.layout)
    _check_radial(tables, cc)
    if src.sidecar is not None:
        _merge_sidecar(tables, src.sidecar)
    return tables


def _check_radial(tables: FeederTables, cc) -> None:
    """Refuse a normal state with a loop or an unreached bus, naming the element and its file."""
    buses = [r["bus"] for r in tables.rows("buses.csv")]
    parent = {b.lower(): b.lower() for b in buses}

    def find(x: str) -> str:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    seen_banks: set[str] = set()
    for r in tables.rows("branches.csv"):
        if r["normally_open"]:
            continue
        bank = (r.get("bank") or "").lower()
        if bank:
            if bank in seen_banks:
                continue
            seen_banks.add(bank)
        a, b = find(r["from_bus"].lower()), find(r["to_bus"].lower())
        if a == b:
            looped = ""
            try:
                pairs = [p.lower() for p in cc.dss.Topology.AllLoopedPairs()]
                if r["element"].lower() in pairs:
                    i = pairs.index(r["element"].lower())
                    mate = pairs[i + 1] if i % 2 == 0 else pairs[i - 1]
                    looped = f" (OpenDSS Topology: looped pair {r['element']} / {mate})"
            except Exception:  # the topology interface is informative only
                pass
            raise element_error(r["element"], f"closes a loop ({r['from_bus']}-{r['to_bus']}): the feeder is not "
                                f"radial in its normal state{looped}; open a tie (switch=yes with 'open "
                                f"{r['element']} term=2', or enabled=false)", cc.files, cc.master)
        parent[a] = b
    src = next(r["bus"] for r in tables.rows("buses.csv") if r["is_source"])
    root = find(src.lower())
    lost = [b for b in buses if find(b.lower()) != root]
    if lost:
        raise FeederFormatError(cc.master, None, f"{len(lost)} bus(es) are not connected to the source {src!r} in "
                                                 f"the normal state: {', '.join(lost[:8])}")


def _merge_sidecar(tables: FeederTables, folder: Path) -> None:
    for name in SIDECAR_FILES:
        path = folder / name
        if not path.is_file():
            continue
        with path.open(newline="", encoding="utf-8-sig") as fh:
            reader = csv.DictReader(fh)
            cols = [c.strip() for c in (reader.fieldnames or [])]
            rows = [{k.strip(): (v or "").strip() for k, v in rec.items() if k is not None} for rec in reader]
        if name == "settings.csv" and name in tables.tables:
            if "key" not in cols or "value" not in cols:
                raise FeederFormatError(path, 0, "missing column(s) key, value")
            base_cols, base = tables.tables[name]
            merged = {r["key"].lower(): r for r in base}
            for r in rows:
                merged[r["key"].strip().lower()] = {c: r.get(c, "") for c in base_cols}
            tables.tables[name] = (base_cols, list(merged.values()))
            tables.notes.append(f"settings from {path} (merged by key)")
        else:
            tables.tables[name] = (cols, rows)
            tables.notes.append(f"{name} from {path}")


def write_feeder_folder(source: DssSource | str | Path, out: str | Path, *, overwrite: bool = False,
                        **options) -> Path:
    """Import ``source`` and write the feeder folder ``out`` (with ``opendss.csv`` and ``IMPORT.md``).

    The folder is written beside ``out`` and renamed into place, so a failed import leaves no
    half-written folder. ``out`` must not exist unless ``overwrite``.
    """
    src = (source if isinstance(source, DssSource) else DssSource(Path(source), **options)).resolved().validate()
    out = Path(out)
    if out.exists() and not overwrite:
        raise FileExistsError(f"{out} exists; choose another folder or overwrite it")
    tables = import_dss(src)
    tmp = out.parent / f".{out.name}.importing-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    try:
        tables.write(tmp)
        _write_source(tmp, src, out.resolve())
        if out.exists():
            shutil.rmtree(out)
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def _write_source(folder: Path, src: DssSource, final: Path) -> None:
    def rel(p: Path) -> str:
        try:
            return os.path.relpath(p, final) if Path(p).resolve().is_relative_to(final) else str(p)
        except ValueError:
            return str(p)

    rows = [("master", rel(src.master))] + [("redirect", rel(p)) for p in src.redirects]
    if src.buscoords:
        rows.append(("buscoords", rel(src.buscoords)))
    rows += [("keep_secondaries", "true" if src.keep_secondaries else "false"), ("layout", src.layout),
             ("max_iterations", str(src.max_iterations)), ("importer_version", IMPORTER_VERSION),
             ("engine", _engine().Basic.Version().splitlines()[0])]
    with (folder / SOURCE_FILE).open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(["key", "value"])
        w.writerows(rows)
