"""The import cache: an OpenDSS circuit is imported once into a feeder folder, then read as a folder.

The cache key hashes the importer version, the import options and the stamps (resolved path,
size, modification time) of every file the circuit reads -- the master, the files it redirects
to, extra files, the coordinates file and the sidecar's assumption files -- so editing any of
them re-imports. Folders live under ``$MARL_RESTORE_CACHE`` (default
``$XDG_CACHE_HOME/marl_restore`` or ``~/.cache/marl_restore``), in ``feeders/<stem>-<key>/``,
and are renamed into place when complete, so concurrent processes never read half a folder.
"""

from __future__ import annotations

import hashlib
import os
import shutil
from pathlib import Path

from .engine import source_files
from .importer import IMPORTER_VERSION, SOURCE_FILE, DssSource, read_source, write_feeder_folder
from .tables import SIDECAR_FILES

__all__ = ["cache_root", "cache_key", "cached_folder", "resolve_feeder_path", "is_dss_folder"]


def cache_root() -> Path:
    env = os.environ.get("MARL_RESTORE_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "marl_restore"


def _stamp(path: Path) -> str:
    try:
        st = path.stat()
        return f"{path}|{st.st_size}|{st.st_mtime_ns}"
    except OSError:
        return f"{path}|missing"


def cache_key(src: DssSource) -> str:
    src = src.resolved()
    files = list(source_files(src.master, src.redirects))
    if src.buscoords:
        files.append(src.buscoords)
    if src.sidecar:
        files += [src.sidecar / n for n in SIDECAR_FILES if (src.sidecar / n).is_file()]
    h = hashlib.sha256()
    h.update(f"importer {IMPORTER_VERSION}|{src.keep_secondaries}|{src.layout}|{src.max_iterations}|"
             f"{[str(p) for p in src.redirects]}|{src.buscoords}|{src.sidecar}".encode())
    for p in files:
        h.update(_stamp(Path(p)).encode())
    return h.hexdigest()[:16]


def cached_folder(src: DssSource) -> Path:
    """The cached feeder folder of ``src``, importing it first when it is not cached yet."""
    src = src.resolved().validate()
    folder = cache_root() / "feeders" / f"{src.master.stem.lower()}-{cache_key(src)}"
    if (folder / "buses.csv").is_file() and (folder / SOURCE_FILE).is_file():
        return folder
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = folder.parent / f".{folder.name}.{os.getpid()}"
    write_feeder_folder(src, tmp, overwrite=True)
    try:
        os.replace(tmp, folder)
    except OSError:  # another process finished first: keep its folder
        shutil.rmtree(tmp, ignore_errors=True)
    return folder


#: the required tables of a feeder folder: a folder with any of them is a CSV folder (however broken)
REQUIRED_TABLES = ("buses.csv", "branches.csv", "lines.csv", "loads.csv")


def is_dss_folder(folder: Path) -> bool:
    """A folder with ``opendss.csv`` and none of the required tables: an OpenDSS feeder folder (imported
    when loaded). A CSV folder that lost a table stays a CSV folder, refused for the missing file."""
    return (folder.is_dir() and (folder / SOURCE_FILE).is_file()
            and not any((folder / n).is_file() for n in REQUIRED_TABLES))


def resolve_feeder_path(path: Path) -> Path:
    """The feeder folder to read for ``path``: a ``.dss`` file or an OpenDSS feeder folder goes through
    the import cache; any other folder is returned as it is."""
    if path.is_file() and path.suffix.lower() == ".dss":
        return cached_folder(DssSource(path))
    if is_dss_folder(path):
        return cached_folder(read_source(path))
    return path
