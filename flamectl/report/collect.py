"""Find the report's inputs: trial folders, folders of trials, and capture sessions with fits.

Any mix of paths is accepted. A directory is classified by what it holds:

- a **capture session** (``session.yaml``, ``shared/spec/capture-format.md``) with its fits files
  (``fits.jsonl``, ``fits-<model>.jsonl``; looked for in the session folder and, for a session
  inside a trial folder, in the trial folder too);
- a **trial folder** (``result.json`` or ``trial.yaml``; layout in ``flamectl/mission/trialdir.py``):
  its ``result.json`` feeds Table II, its RGB close-up and hot-spot mask Fig. 7, and the capture
  sessions below it Table I;
- otherwise a **folder of trials/sessions**, searched a few levels down.

Nothing here raises on damaged input: every input (or part of one: a fits line, a frame line) that
cannot be used is recorded as a :class:`Skipped` with the reason, and the rest goes on.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from flamectl.errors import FlamectlError, FormatError
from flamectl.io.atomic import read_jsonl
from flamectl.io.capture import Frame, Session
from flamectl.io.paths import OutsideFolder, is_inside, resolve_inside
from flamectl.io.yamlfile import load_yaml_file

REPORT_MARKER = "flamectl-report/1"
_MAX_DEPTH = 4
_IMAGE_EXT = (".png", ".jpg", ".jpeg")


@dataclass(frozen=True)
class Skipped:
    """An input, or part of one, left out of the report, and why."""

    path: str
    reason: str


@dataclass(frozen=True, eq=False)
class FitsInput:
    """One model's fit records for a session. ``records``: frame id → record (``error`` ones too)."""

    path: Path
    model: str
    records: dict[str, dict[str, Any]]


@dataclass(frozen=True, eq=False)
class SessionInput:
    """A readable capture session, its frames and its fits per model label."""

    path: Path
    label: str
    session: Session
    frames: list[Frame]
    fits: dict[str, FitsInput]
    trial: str | None = None
    wind: str | None = None

    def wind_of(self, frame: Frame) -> str | None:
        """The frame's wind label, else the session's (a trial's ``wind``)."""
        return frame.wind or self.wind

    def frame(self, frame_id: str) -> Frame | None:
        for f in self.frames:
            if f.id == frame_id:
                return f
        return None


@dataclass(frozen=True, eq=False)
class TrialInput:
    """A trial folder with a readable ``result.json``.

    ``weed_bbox`` is ``[u0, v0, u1, v1]`` pixels of the RGB close-up; ``hotspot_center`` the hot
    spot's centre in the same image (pixels) when the trial recorded it so.
    """

    path: Path
    label: str
    index: int
    status: str
    precision: float | None
    center_offset_cm: float | None
    reason: str | None
    result: dict[str, Any]
    sessions: list[SessionInput] = field(default_factory=list)
    closeup: Path | None = None
    hotspot_mask: Path | None = None


@dataclass(eq=False)
class Inputs:
    """Everything found. ``sessions`` holds every session, those inside trial folders included."""

    trials: list[TrialInput] = field(default_factory=list)
    sessions: list[SessionInput] = field(default_factory=list)
    skipped: list[Skipped] = field(default_factory=list)

    def skip(self, path: Path | str, reason: str) -> None:
        self.skipped.append(Skipped(str(path), reason))


def is_report_dir(path: Path) -> bool:
    """Whether ``path`` is an output folder of ``flamectl report`` (never an input)."""
    j = path / "report.json"
    if not j.is_file():
        return False
    try:
        meta = json.loads(j.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(meta, dict) and meta.get("format") == REPORT_MARKER


def is_session_dir(path: Path) -> bool:
    return (path / "session.yaml").is_file()


def is_trial_dir(path: Path) -> bool:
    return (path / "result.json").is_file() or (path / "trial.yaml").is_file()


# --- sessions and fits ---------------------------------------------------------------------


def _model_from_name(path: Path) -> str | None:
    m = re.fullmatch(r"fits[-_](.+)\.jsonl", path.name)
    return m.group(1) if m else None


def _valid_fit(rec: dict[str, Any]) -> str | None:
    """Why a (non-error) fit record cannot be evaluated, or None."""
    try:
        c = np.asarray(rec["center"], dtype=np.float64)
        r = np.asarray(rec["radius"], dtype=np.float64)
    except (KeyError, TypeError, ValueError):
        return "'center' (N,3) and 'radius' (N,) are required"
    if c.ndim != 2 or c.shape[1] != 3 or c.shape[0] < 2 or r.shape != (c.shape[0],):
        return f"center must be (N,3) with N >= 2 and radius (N,), got {c.shape} and {r.shape}"
    if not (np.all(np.isfinite(c)) and np.all(np.isfinite(r))) or np.any(r < 0):
        return "center/radius must be finite and radius >= 0"
    return None


def read_fits_lenient(path: Path, inputs: Inputs) -> dict[str, list[dict[str, Any]]]:
    """Fit records of a fits file grouped by model; every unusable line is listed as skipped."""
    warnings: list[str] = []
    try:
        records = read_jsonl(path, warn=warnings.append)
    except OSError as err:
        inputs.skip(path, f"fits file not readable ({err.strerror or err})")
        return {}
    except FormatError as err:
        inputs.skip(path, str(err))
        return {}
    for w in warnings:
        inputs.skip(path, w.removeprefix(f"{path}:").strip() if w.startswith(str(path)) else w)
    default = _model_from_name(path)
    if default is None:
        # error records need not name their model: take the file's one model if it has one
        named = {str(r["model"]) for r in records if r.get("model") and "error" not in r}
        default = named.pop() if len(named) == 1 else None
    by_model: dict[str, list[dict[str, Any]]] = {}
    for n, rec in enumerate(records, start=1):
        if "id" not in rec:
            inputs.skip(path, f"record {n}: missing 'id'")
            continue
        if "error" not in rec:
            why = _valid_fit(rec)
            if why:
                inputs.skip(path, f"record {rec['id']}: {why}")
                continue
        model = str(rec.get("model") or default or "unknown")
        by_model.setdefault(model, []).append(rec)
    if not records and not warnings:
        inputs.skip(path, "fits file is empty")
    return by_model


def _read_frames(session: Session, inputs: Inputs) -> list[Frame]:
    path = session.frames_file
    if not path.is_file():
        inputs.skip(path, "frames file not found")
        return []

    def skip(message: str) -> None:
        inputs.skip(path, message.removeprefix(f"{path}:").strip())

    frames: list[Frame] = []
    seen: set[str] = set()
    for f in session.frames(on_error=skip, warn=skip):
        if f.id in seen:
            skip(f"frame {f.id}: duplicate frame id, the later line ignored")
            continue
        seen.add(f.id)
        frames.append(f)
    return frames


def fits_files(session_dir: Path, extra_dirs: Iterable[Path] = ()) -> list[Path]:
    """The fits files of a session: ``fits*.jsonl`` in its folder (and in ``extra_dirs``)."""
    out: list[Path] = []
    for d in (session_dir, *extra_dirs):
        out.extend(sorted(p for p in d.glob("fits*.jsonl") if p.is_file()))
    return out


def load_session(
    path: Path, inputs: Inputs, extra_fit_dirs: Iterable[Path] = (), trial: str | None = None
) -> SessionInput | None:
    """Open a session and its fits, or record why not. Sessions without any fit are kept (Fig. 7
    needs none) but contribute nothing to Table I."""
    try:
        session = Session.open(path)
    except FlamectlError as err:
        inputs.skip(path, f"not a readable capture session: {err}")
        return None
    frames = _read_frames(session, inputs)
    fits: dict[str, FitsInput] = {}
    for fp in fits_files(path, extra_fit_dirs):
        for model, recs in read_fits_lenient(fp, inputs).items():
            label = model if model not in fits else f"{model} [{fp.name}]"
            fits[label] = FitsInput(fp, label, {str(r["id"]): r for r in recs})
    ids = {f.id for f in frames}
    for fi in fits.values():
        missing = [k for k in fi.records if k not in ids]
        if missing:
            more = f" (+{len(missing) - 5} more)" if len(missing) > 5 else ""
            inputs.skip(
                fi.path, f"fits for frames not in the session: {', '.join(missing[:5])}{more}"
            )
    return SessionInput(path, path.name, session, frames, fits, trial)


# --- trials --------------------------------------------------------------------------------


def _num(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, int | float):
        return None
    return float(v) if np.isfinite(v) else None


def _trial_index(result: dict[str, Any], path: Path) -> int:
    i = result.get("trial")
    if isinstance(i, int) and not isinstance(i, bool):
        return i
    m = re.search(r"(\d+)$", path.name)
    return int(m.group(1)) if m else 0


def _inside(path: Path, name: str, inputs: Inputs, what: str) -> Path | None:
    """``path / name`` if it is a file inside the trial folder; else skipped with the reason."""
    try:
        p = resolve_inside(path, name)
    except OutsideFolder as err:
        inputs.skip(path, f"{what}: {err}: not used")
        return None
    return p if p.is_file() else None


def _found_inside(path: Path, hits: Iterable[Path], inputs: Inputs, what: str) -> list[Path]:
    return sorted(
        p for h in hits if (p := _inside(path, str(h.relative_to(path)), inputs, what)) is not None
    )


def _find_closeup(path: Path, result: dict[str, Any], inputs: Inputs) -> Path | None:
    """The RGB close-up the weed box refers to: named by the result, ``verify/closeup_rgb.png``,
    the last ``stage: closeup`` frame of ``rgbd/frames.jsonl``, or a file called ``*closeup*``.
    (A survey image is never used: the weed box is not in its coordinates.) Only files inside
    the trial folder (symlinks resolved) are used; others are skipped inputs."""
    for key in ("closeup", "rgb_closeup", "rgb_image", "closeup_image"):
        v = result.get(key)
        if isinstance(v, str) and (p := _inside(path, v, inputs, f"result.json {key}")):
            return p
    if p := _inside(path, "verify/closeup_rgb.png", inputs, "verify/closeup_rgb.png"):
        return p
    index = path / "rgbd" / "frames.jsonl"
    if index.is_file() and is_inside(path, "rgbd/frames.jsonl"):
        try:
            recs = read_jsonl(index)
        except (OSError, FormatError):
            recs = []
        for rec in reversed(recs):
            c = rec.get("color")
            if (
                rec.get("stage") == "closeup"
                and isinstance(c, str)
                and (p := _inside(path, c, inputs, "rgbd/frames.jsonl color"))
            ):
                return p
    hits = _found_inside(
        path,
        (
            h
            for h in path.rglob("*closeup*")
            if h.suffix.lower() in _IMAGE_EXT and "depth" not in h.name.lower()
        ),
        inputs,
        "close-up image",
    )
    return hits[-1] if hits else None


def _find_hotspot(path: Path, result: dict[str, Any], inputs: Inputs) -> Path | None:
    for key in ("hotspot_mask", "hotspot_image"):
        v = result.get(key)
        if isinstance(v, str) and (p := _inside(path, v, inputs, f"result.json {key}")):
            return p
    if p := _inside(path, "verify/hotspot_rgb.png", inputs, "verify/hotspot_rgb.png"):
        return p
    hits = _found_inside(
        path,
        (h for h in path.rglob("*hotspot*") if h.suffix.lower() in _IMAGE_EXT),
        inputs,
        "hot-spot image",
    )
    return hits[0] if hits else None


def _trial_wind(path: Path, result: dict[str, Any] | None) -> str | None:
    """The trial's wind label: ``result.json``'s ``wind``, else ``trial.yaml``'s."""
    w = (result or {}).get("wind")
    if w is None and (path / "trial.yaml").is_file():
        try:
            info = load_yaml_file(path / "trial.yaml")
        except (OSError, ValueError, yaml.YAMLError):
            info = None
        if isinstance(info, dict):
            w = info.get("wind")
    return str(w) if isinstance(w, str) and w else None


def _sessions_under(path: Path, depth: int = 3) -> list[Path]:
    out: list[Path] = []
    if depth < 0 or not path.is_dir():
        return out
    for child in sorted(path.iterdir()):
        if not child.is_dir() or child.name.startswith("."):
            continue
        if is_session_dir(child):
            out.append(child)
        elif not is_report_dir(child):
            out.extend(_sessions_under(child, depth - 1))
    return out


def load_trial(path: Path, inputs: Inputs) -> None:
    """Read a trial folder into ``inputs`` (its sessions even when its result is unusable)."""
    result: dict[str, Any] | None = None
    rj = path / "result.json"
    if not rj.is_file():
        inputs.skip(path, "trial folder without result.json: not in Table II")
    else:
        try:
            raw = json.loads(rj.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, ValueError) as err:
            inputs.skip(rj, f"not valid JSON ({str(err).splitlines()[0]}): not in Table II")
            raw = None
        if raw is not None and not isinstance(raw, dict):
            inputs.skip(rj, "expected a JSON object: not in Table II")
        elif raw is not None:
            result = raw
    label = path.name
    wind = _trial_wind(path, result)
    sessions: list[SessionInput] = []
    if is_session_dir(path):
        s = load_session(path, inputs, trial=label)
        if s is not None:
            sessions.append(replace(s, wind=wind))
    for sp in _sessions_under(path):
        extra = [path] if sp.parent == path else []
        s = load_session(sp, inputs, extra_fit_dirs=extra, trial=label)
        if s is not None:
            sessions.append(replace(s, label=f"{label}/{sp.name}", wind=wind))
    inputs.sessions.extend(sessions)
    if result is None:
        return
    status = str(result.get("status", "ok"))
    precision = _num(result.get("precision"))
    offset = _num(result.get("center_offset_cm"))
    reason = result.get("reason")
    if status == "ok" and (precision is None or offset is None):
        inputs.skip(rj, "status ok but precision/center_offset_cm missing or not numbers")
    inputs.trials.append(
        TrialInput(
            path=path,
            label=label,
            index=_trial_index(result, path),
            status=status,
            precision=precision,
            center_offset_cm=offset,
            reason=str(reason) if reason not in (None, "") else None,
            result=result,
            sessions=sessions,
            closeup=_find_closeup(path, result, inputs),
            hotspot_mask=_find_hotspot(path, result, inputs),
        )
    )


# --- discovery -----------------------------------------------------------------------------


def _walk(path: Path, inputs: Inputs, depth: int) -> bool:
    """Classify ``path``; returns whether anything usable-or-listed was found there."""
    if is_report_dir(path):
        return False
    if is_trial_dir(path):
        load_trial(path, inputs)
        return True
    if is_session_dir(path):
        s = load_session(path, inputs)
        if s is not None:
            inputs.sessions.append(s)
        return True
    if depth <= 0:
        return False
    found = False
    try:
        children = sorted(p for p in path.iterdir() if p.is_dir() and not p.name.startswith("."))
    except OSError as err:
        inputs.skip(path, f"not readable ({err.strerror or err})")
        return True
    for child in children:
        found |= _walk(child, inputs, depth - 1)
    return found


def collect(paths: Iterable[Path | str]) -> Inputs:
    """Discover every trial and session under ``paths`` (any mix); never raises on bad input."""
    inputs = Inputs()
    seen: set[Path] = set()
    for p in paths:
        path = Path(p)
        key = path.resolve()
        if key in seen:
            continue
        seen.add(key)
        if not path.exists():
            inputs.skip(path, "not found")
        elif not path.is_dir():
            inputs.skip(
                path, "not a folder (expected a trial folder, a folder of trials or a session)"
            )
        elif not _walk(path, inputs, _MAX_DEPTH):
            inputs.skip(path, "no trial folders or capture sessions found in it")
    _dedupe_labels(inputs)
    inputs.trials.sort(key=lambda t: (t.index, str(t.path)))
    return inputs


def _dedupe_labels(inputs: Inputs) -> None:
    """Make trial labels unique (the same index from two folders of trials)."""
    counts: dict[int, int] = {}
    for t in inputs.trials:
        counts[t.index] = counts.get(t.index, 0) + 1
    for i, t in enumerate(inputs.trials):
        lab = (
            str(t.index)
            if counts[t.index] == 1
            else f"{t.index} ({t.path.parent.name}/{t.path.name})"
        )
        inputs.trials[i] = _replace_label(t, lab)


def _replace_label(t: TrialInput, label: str) -> TrialInput:
    return replace(t, label=label)
