"""A self-contained HTML viewer of one recorded episode, or of two of the same scenario side by side.

``write_viewer(["ep.jsonl"], "ep.html")`` writes one HTML file that opens offline (no network, no
CDN): the plain JS and CSS of ``static/`` inlined, and the episode as compact arrays
(:mod:`marl_restore.replay.viewer_data`) computed here once, so that the page only indexes and
draws. It shows the feeder and road map (energized sections, damage unknown / known / repaired,
closed roads, depots, critical loads, crews moving along their routes coloured by status), a time
slider with play / pause and step-to-decision, the served-MW curve, per-crew Gantt lanes, and the
record of a clicked crew or decision (feasible count, chosen action, top-k probabilities and value
for learned policies, what greedy-value would do, reward since the crew's last decision).

Values the page shows are also exposed as element ids and ``data-*`` attributes (for example
``#p0-energized[data-share]``, ``#p0-crews tr[data-crew][data-status]``, ``#p0-record``), which
the browser test reads; ``<html data-ready="1">`` is set after the first draw.
"""

from __future__ import annotations

import html
import json
from importlib import resources
from pathlib import Path
from typing import Sequence

from .._atomic import atomic_open
from ..grid import FeederFormatError, load_feeder
from .format import ReplayFormatError
from .inspect import STATUS_COLORS, Replay, load_replay
from .viewer_data import STATUSES, US_PER_H, check_replay, feeder_geometry, replay_data

__all__ = ["ViewerError", "build_viewer", "write_viewer", "viewer_path_for"]

MAX_REPLAYS = 2


class ViewerError(ValueError):
    """A viewer cannot be built or written (the message says which file and why)."""


def _load(path: Path) -> Replay:
    if path.is_dir():
        raise ViewerError(f"{path} is a folder, not a replay file (.jsonl)")
    try:
        rep = load_replay(path)
    except (ReplayFormatError, FileNotFoundError):
        raise
    except OSError as exc:
        raise ViewerError(f"cannot read {path}: {exc.strerror or exc}") from None
    check_replay(rep)
    return rep


def _pane(rep: Replay, feeder) -> dict:
    try:
        return replay_data(rep, feeder)
    except (ReplayFormatError, ViewerError):
        raise
    except (KeyError, TypeError, ValueError, IndexError) as exc:  # fields of the wrong type or range
        raise ReplayFormatError(f"{rep.path}: a malformed replay ({type(exc).__name__}: {exc})") from None


def _feeder_of(rep: Replay, feeder: str | None):
    cfg = rep.header.get("config")
    names = [feeder] if feeder else [n for n in ((cfg or {}).get("feeder") if isinstance(cfg, dict) else None,
                                                 rep.header.get("feeder")) if n]
    # the protection view it was recorded with (files from before operations v2: the published one)
    protection = cfg.get("protection", "published") if isinstance(cfg, dict) else "published"
    err = None
    for name in dict.fromkeys(names):
        try:
            return load_feeder(str(name), protection=None if protection is None else str(protection))
        except (FileNotFoundError, FeederFormatError, ValueError) as exc:
            err = exc
    hint = "" if feeder else "; pass the feeder folder with --feeder"
    raise ViewerError(f"{rep.path}: cannot load its feeder {names[0]!r} ({err}){hint}")


def _scenario_key(rep: Replay) -> tuple:
    h = rep.header
    return h.get("feeder"), h.get("family"), h.get("scenario_seed"), h.get("fingerprint")


def _check_same_scenario(reps: Sequence[Replay]) -> None:
    a = reps[0]
    for b in reps[1:]:
        if _scenario_key(a) != _scenario_key(b):
            fa, fb = (f"{r.header.get('feeder')} {r.header.get('family')} seed {r.header.get('scenario_seed')}"
                      for r in (a, b))
            extra = " (same seed, different storm fingerprints)" if fa == fb else ""
            raise ViewerError(f"{a.path.name} ({fa}) and {b.path.name} ({fb}) are replays of different "
                              f"scenarios{extra}; side by side compares two replays of one scenario")


def _static(name: str) -> str:
    return resources.files("marl_restore.replay").joinpath("static", name).read_text(encoding="utf-8")


def _status_colors() -> dict[str, str]:
    from matplotlib.colors import to_hex  # lazy: matplotlib is slow to import

    return {s: to_hex(STATUS_COLORS[s]) for s in STATUSES}


def build_viewer(paths: Sequence[str | Path], feeder: str | None = None) -> str:
    """The HTML text of a viewer of ``paths`` (one replay, or two of the same scenario)."""
    paths = [Path(p) for p in paths]
    if not 1 <= len(paths) <= MAX_REPLAYS:
        raise ViewerError(f"give one replay, or two of the same scenario to compare (got {len(paths)})")
    reps = [_load(p) for p in paths]
    _check_same_scenario(reps)
    fd = _feeder_of(reps[0], feeder)
    data = {"format": 1, "us_per_h": US_PER_H, "statuses": list(STATUSES), "status_colors": _status_colors(),
            "feeder": feeder_geometry(fd), "panes": [_pane(r, fd) for r in reps]}
    payload = json.dumps(data, separators=(",", ":"), allow_nan=False, ensure_ascii=False).replace("<", "\\u003c")
    h = reps[0].header
    title = f"{h['feeder']} · {h.get('family', '')} · seed {h.get('scenario_seed')} · " + \
        " vs ".join(str(r.header.get("label", r.path.stem)) for r in reps)
    page = _static("viewer.html")
    for key, value in (("{{TITLE}}", html.escape(title)), ("{{CSS}}", _static("viewer.css")),
                       ("{{JS}}", _static("viewer.js"))):
        page = page.replace(key, value)
    return page.replace("{{DATA}}", payload)


def viewer_path_for(replay: str | Path) -> Path:
    """Where the viewer of a replay goes by default: beside it, ``.html`` for ``.jsonl``."""
    return Path(replay).with_suffix(".html")


def write_viewer(paths: Sequence[str | Path], out: str | Path | None = None, feeder: str | None = None) -> Path:
    """Build the viewer of ``paths`` and write it atomically to ``out`` (default: beside the first)."""
    text = build_viewer(paths, feeder=feeder)
    out = Path(out) if out is not None else viewer_path_for(paths[0])
    if out.is_dir():
        raise ViewerError(f"cannot write {out}: it is a folder; give a file name such as {out / 'episode.html'}")
    try:
        with atomic_open(out, "w", encoding="utf-8") as fh:
            fh.write(text)
    except OSError as exc:
        raise ViewerError(f"cannot write {out}: {exc.strerror or exc}") from None
    return out
