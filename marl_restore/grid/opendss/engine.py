"""Compiling an OpenDSS circuit with OpenDSSDirect.py, with errors that name the file and element.

Every compile runs in its own engine context (``opendssdirect.NewContext()``), so an import never
disturbs a circuit that the reference power flow (:mod:`.reference`) keeps compiled, and the
process working directory is never changed (``AllowChangeDir(False)``; paths are absolute).

An engine error is re-raised as a one-line :class:`~marl_restore.grid.io.FeederFormatError`
whose ``file`` is the ``.dss`` file and line that OpenDSS names (or the master) and whose
problem carries OpenDSS's own message, e.g.
``Lines.dss, row 12: OpenDSS could not compile the circuit: (#401) Line.l1.LineCode: LineCode
object "nothere" not found.`` (``row`` is the 1-based line of the file).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from ..io import FeederFormatError

__all__ = ["CompiledCircuit", "compile_circuit", "source_files", "locate_definition", "dss_error"]

_FILE_LINE = re.compile(r'\[file: "(?P<file>[^"]*)", line: (?P<line>\d+)\]')
_INCLUDE = re.compile(r'^\s*(?:redirect|compile|buscoords)\s+[\(\["]*(?P<path>[^\s\)\]"!]+)', re.IGNORECASE)


def _engine():
    try:
        import opendssdirect  # lazy: loads the engine's shared library; only imports and references need it
    except ImportError as exc:  # pragma: no cover - a declared dependency
        raise ImportError("importing OpenDSS feeders needs OpenDSSDirect.py (pip install OpenDSSDirect.py)") from exc
    return opendssdirect


def dss_error(exc: Exception, master: Path, action: str) -> FeederFormatError:
    """A one-line :class:`FeederFormatError` from an engine exception (file and line as OpenDSS names them)."""
    text = str(exc.args[1] if len(getattr(exc, "args", ())) > 1 else exc)
    code = exc.args[0] if len(getattr(exc, "args", ())) > 1 else None
    m = _FILE_LINE.search(text)
    file, row = (Path(m.group("file")), int(m.group("line"))) if m else (master, None)
    message = " ".join(_FILE_LINE.sub("", text).split())
    prefix = f"(#{code}) " if code is not None else ""
    return FeederFormatError(file, row, f"OpenDSS could not {action}: {prefix}{message}")


@dataclass
class CompiledCircuit:
    """A circuit compiled in its own engine context.

    Attributes:
        dss: the OpenDSSDirect context (``dss.Lines``, ``dss.Circuit`` ...).
        master: absolute path of the master file.
        files: every file read (the master, redirected files, extra files, bus coordinates).
    """

    dss: object
    master: Path
    files: tuple[Path, ...]

    def command(self, text: str, action: str = "run a command") -> str:
        try:
            self.dss.Text.Command(text)
        except Exception as exc:  # DSSException
            raise dss_error(exc, self.master, action) from None
        return self.dss.Text.Result()


def source_files(master: Path, extra: tuple[Path, ...] = ()) -> tuple[Path, ...]:
    """The master and the files it (recursively) redirects to, compiles or reads coordinates from.

    A best-effort scan of ``Redirect``/``Compile``/``BusCoords`` commands (relative paths resolve
    against the including file's folder, as OpenDSS does); used for cache stamps and to locate
    element definitions. Missing files are skipped here; the engine reports them.
    """
    seen: list[Path] = []
    stack = [Path(master).resolve()] + [Path(p).resolve() for p in extra]
    while stack:
        path = stack.pop(0)
        if path in seen or not path.is_file():
            continue
        seen.append(path)
        try:
            text = path.read_text(encoding="utf-8", errors="replace")
        except OSError:
            continue
        in_comment = False
        for line in text.splitlines():
            s = line.strip()
            if in_comment:
                in_comment = "*/" not in s
                continue
            if s.startswith("/*"):
                in_comment = "*/" not in s
                continue
            m = _INCLUDE.match(s)
            if m:
                stack.append((path.parent / m.group("path")).resolve())
    return tuple(seen)


def locate_definition(element: str, files: tuple[Path, ...]) -> tuple[Path, int] | None:
    """``(file, 1-based line)`` of the ``New <Class>.<name>`` command defining ``element``, if found."""
    cls, _, name = element.partition(".")
    pat = re.compile(r"^\s*new\s+(?:object\s*=\s*)?" + re.escape(cls) + r"\." + re.escape(name) + r"(?=[\s\"'\]]|$)",
                     re.IGNORECASE)
    for path in files:
        try:
            for i, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), start=1):
                if pat.match(line):
                    return path, i
        except OSError:
            continue
    return None


def element_error(element: str, problem: str, files: tuple[Path, ...], master: Path) -> FeederFormatError:
    """A :class:`FeederFormatError` at the definition of ``element`` (or the master when not found)."""
    where = locate_definition(element, files)
    file, row = where if where else (master, None)
    return FeederFormatError(file, row, f"{element}: {problem}")


def compile_circuit(master: str | Path, redirects: tuple[str | Path, ...] = (), buscoords: str | Path | None = None,
                    max_iterations: int = 20) -> CompiledCircuit:
    """Compile ``master`` (then each of ``redirects`` and ``buscoords``) in a fresh engine context.

    Raises:
        FileNotFoundError: the master does not exist.
        FeederFormatError: OpenDSS refused a command (its message, file and line), or no circuit
            was defined.
    """
    master = Path(master).resolve()
    if not master.is_file():
        raise FileNotFoundError(f"OpenDSS master file {master} does not exist")
    extra = tuple(Path(p).resolve() for p in redirects)
    for p in extra + ((Path(buscoords).resolve(),) if buscoords else ()):
        if not p.is_file():
            raise FileNotFoundError(f"{p} (given with the OpenDSS master {master.name}) does not exist")
    dss = _engine().NewContext()
    dss.Basic.AllowChangeDir(False)
    dss.Basic.AllowForms(False)
    cc = CompiledCircuit(dss, master, source_files(master, extra))
    cc.command("clear", "reset the engine")
    cc.command(f"compile [{master}]", "compile the circuit")
    if dss.Circuit.Name() == "" or dss.Vsources.Count() == 0:
        raise FeederFormatError(master, None, "OpenDSS compiled no circuit (no 'New Circuit.NAME' command): "
                                              "the feeder has no source")
    for p in extra:
        cc.command(f"redirect [{p}]", f"read {p.name}")
    if buscoords:
        bc = Path(buscoords).resolve()
        cc.command(f"buscoords [{bc}]", f"read bus coordinates from {bc.name}")
        cc.files = cc.files + (bc,)
    cc.command(f"set maxiterations={int(max_iterations)}")
    return cc
