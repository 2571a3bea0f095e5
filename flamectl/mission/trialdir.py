"""The trial folder: written incrementally and crash-safe, one folder per trial.

Layout (``flamectl run-trial`` makes one *run* folder per invocation, never reusing one)::

    OUT/                              default ./trials
      run-YYYYmmdd-HHMMSS[-N]/        one per invocation (-2, -3, ... if the name exists)
        run.json                      {"trials": [result, ...], "mean_precision", "mean_center_offset_cm",
                                       "ok", "aborted", "seed", "wind", "flame_model"}; rewritten after each trial
        trial-001/
          trial.yaml                  config snapshot (secrets redacted), trial index, seed, software version,
                                      wind, flame model, start time (wall, ISO 8601)
          events.jsonl                one fsync'd line per event: {"t": s (robot clock), "event": name,
                                      "wall": unix s, ...}; names: trial_start, stage, detected, park,
                                      gas_open, flame_confirmed, gas_closed (and the controller's
                                      torch_state, interlock, ignition_*), flame_fit, flame_fit_summary,
                                      workspace, base_goal, base_arrived, weed_located, target_rejected,
                                      aim, burn_end, verified, aborted, trial_end
          result.json                 atomic; see below
          capture/                    flamectl-capture/1 session (shared/spec/capture-format.md) of every
                                      thermal pair used; labels.stage = "flame_fit" | "flame_update" | "aim_fit"
                                      | "post_flame" (the post-flame frame has cam1 only)
          fits.jsonl                  flame-fit records (same format as `flamectl flame-fit`), id = capture
                                      frame id; plus a "stage" key
          rgbd/
            frames.jsonl              {"id", "t", "stage": "survey"|"closeup"|"post_flame", "color": rel path,
                                       "depth": rel path, "depth_scale_m": 0.001, "camera": camera block,
                                       "T_odom_rgbd": 4x4, "T_body_rgbd": 4x4}
            NNNNNN_color.png          8-bit BGR colour
            NNNNNN_depth.png          16-bit depth in millimetres aligned to colour (0 = no depth)
          verify/                     the evaluation images (the paper's Fig. 7)
            closeup_rgb.png           the RGB close-up the weed box was detected in (pre-flame)
            post_thermal.png          post-flame thermal image of the end-effector camera (16-bit
                                      radiometric PNG, K = count × 0.01)
            hotspot_thermal.png       the thresholded hot spot in that thermal image (8-bit, 255 = hot)
            hotspot_rgb.png           the hot spot reprojected into the close-up RGB view (8-bit, 255 = hot)
            overlay.png               close-up with the weed box (green) and the hot spot (red)
            verify.json               threshold, pixel counts, centres (px and odom metres), details

``result.json``::

    {"trial": 1, "status": "ok" | "aborted", "reason": null | "why",
     "precision": 0.97,                 # share (0..1) of the hot area inside the weed box (RGB pixels)
     "center_offset_cm": 1.2,           # weed centre ↔ hot-spot centre on the ground, cm
     "weed_bbox": [x0, y0, x1, y1],     # in the close-up RGB image, pixel-edge coordinates
     "hotspot_center": [u, v],          # in the close-up RGB image, OpenCV pixel coordinates
     "weed_center_odom": [x, y, z], "hotspot_center_odom": [x, y, z],
     "seed": 0, "wind": "light", "flame_model": "arc", "sim_time_s": 41.2, "wall_time_s": 6.1,
     "truth": {...}}                    # only when the simulator knows the truth (extra keys)

Crash safety: result.json is written first, at creation, as ``status: aborted, reason: "incomplete
..."``, and atomically replaced when the trial ends; every JSONL line is fsync'd; every image is
written atomically before the line that names it. A folder killed at any moment is readable.
"""

from __future__ import annotations

import datetime as _dt
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml
from numpy.typing import NDArray

from flamectl import __version__
from flamectl.config.secrets import redact as redact_secrets
from flamectl.errors import FormatError
from flamectl.geometry.camera import PinholeCamera
from flamectl.io.atomic import (
    JsonlAppender,
    atomic_write_bytes,
    atomic_write_text,
    read_jsonl,
    to_jsonable,
)
from flamectl.io.calibfile import camera_block
from flamectl.io.capture import SessionWriter
from flamectl.io.events import EventLog, read_events
from flamectl.io.thermal import DEFAULT_SCALE_K, encode_thermal_png
from flamectl.io.yamlfile import load_yaml_file

INCOMPLETE = "incomplete: the run ended before this trial finished"
DEPTH_SCALE_M = 0.001
_SECRET = re.compile(r"(password|passwd|secret|token|api[_-]?key|credential)", re.IGNORECASE)


def redact(obj: Any) -> Any:
    """A copy of a config mapping with the values of secret-looking keys replaced."""
    if isinstance(obj, dict):
        return {
            k: ("<redacted>" if _SECRET.search(str(k)) and v is not None else redact(v))
            for k, v in obj.items()
        }
    if isinstance(obj, list):
        return [redact(v) for v in obj]
    return obj


def _png(img: NDArray[Any]) -> bytes:
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        msg = "could not encode PNG"
        raise FormatError(msg)
    return bytes(buf.tobytes())


def new_run_dir(out: Path, now: _dt.datetime | None = None) -> Path:
    """Create and return a fresh run folder under ``out`` (never an existing one)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    stamp = (now or _dt.datetime.now()).strftime("run-%Y%m%d-%H%M%S")
    for n in range(1, 10_000):
        p = out / (stamp if n == 1 else f"{stamp}-{n}")
        try:
            p.mkdir()
        except FileExistsError:
            continue
        return p
    msg = f"{out}: cannot find a free run folder name"
    raise FormatError(msg)


class TrialDir:
    """Writer of one trial folder (see the module docstring for the layout).

    Creating it writes ``trial.yaml`` and a provisional ``result.json`` (aborted, incomplete) and
    opens ``events.jsonl``; everything after is appended or atomically replaced.
    """

    def __init__(
        self,
        root: Path,
        trial: int,
        *,
        config_snapshot: dict[str, Any] | None = None,
        meta: dict[str, Any] | None = None,
        now: Any = None,
        thermal_scale_K: float = DEFAULT_SCALE_K,
    ) -> None:
        self.root = Path(root)
        self.thermal_scale_K = thermal_scale_K
        if (self.root / "result.json").exists():
            msg = f"{self.root}: a trial folder already exists here (never overwritten)"
            raise FormatError(msg)
        self.root.mkdir(parents=True, exist_ok=True)
        self.trial = int(trial)
        self._now = now or (lambda: 0.0)
        info: dict[str, Any] = {
            "trial": self.trial,
            "software": {"name": "flamectl", "version": __version__},
            "started": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        }
        info.update(meta or {})
        info["config"] = redact(to_jsonable(config_snapshot or {}))
        atomic_write_text(
            self.root / "trial.yaml",
            yaml.safe_dump(redact_secrets(to_jsonable(info)), sort_keys=False),
        )
        self.result: dict[str, Any] = {
            "trial": self.trial,
            "status": "aborted",
            "reason": INCOMPLETE,
            "precision": None,
            "center_offset_cm": None,
            "weed_bbox": None,
            "hotspot_center": None,
        }
        self._write_result()
        self.events = EventLog(self.root / "events.jsonl", self._now)
        self._session: SessionWriter | None = None
        self._fits: JsonlAppender | None = None
        self._rgbd: JsonlAppender | None = None
        self._rgbd_count = 0
        self.finalised = False

    # -- incremental records -------------------------------------------------------------
    def session(self, cameras: dict[str, PinholeCamera], threshold_K: float) -> SessionWriter:
        """The capture session of this trial's thermal pairs (created on first use)."""
        if self._session is None:
            self._session = SessionWriter(
                self.root / "capture",
                cameras,
                threshold_K,
                self.thermal_scale_K,
                extra_meta={"trial": self.trial},
            )
        return self._session

    def add_fit(self, record: dict[str, Any]) -> None:
        if self._fits is None:
            self._fits = JsonlAppender(self.root / "fits.jsonl")
        self._fits.append(record)

    def add_rgbd(
        self,
        color_bgr: NDArray[np.uint8],
        depth_m: NDArray[np.floating],
        camera: PinholeCamera,
        t: float,
        stage: str,
        T_odom_rgbd: NDArray[np.float64] | None = None,
        T_body_rgbd: NDArray[np.float64] | None = None,
    ) -> str:
        """Store one RGB-D frame (colour PNG + 16-bit depth in mm); returns its id."""
        (self.root / "rgbd").mkdir(exist_ok=True)
        self._rgbd_count += 1
        fid = f"{self._rgbd_count:06d}"
        color_rel, depth_rel = f"rgbd/{fid}_color.png", f"rgbd/{fid}_depth.png"
        atomic_write_bytes(self.root / color_rel, _png(np.asarray(color_bgr, dtype=np.uint8)))
        d = np.nan_to_num(np.asarray(depth_m, dtype=np.float64), nan=0.0, posinf=0.0, neginf=0.0)
        mm = np.clip(np.rint(d / DEPTH_SCALE_M), 0, 65535).astype(np.uint16)
        atomic_write_bytes(self.root / depth_rel, _png(mm))
        rec: dict[str, Any] = {
            "id": fid,
            "t": round(float(t), 6),
            "stage": stage,
            "color": color_rel,
            "depth": depth_rel,
            "depth_scale_m": DEPTH_SCALE_M,
            "camera": camera_block(camera),
        }
        if T_odom_rgbd is not None:
            rec["T_odom_rgbd"] = np.round(T_odom_rgbd, 9).tolist()
        if T_body_rgbd is not None:
            rec["T_body_rgbd"] = np.round(T_body_rgbd, 9).tolist()
        if self._rgbd is None:
            self._rgbd = JsonlAppender(self.root / "rgbd" / "frames.jsonl")
        self._rgbd.append(rec)
        return fid

    def write_image(self, rel: str, img: NDArray[Any]) -> Path:
        """Write an 8-bit or 16-bit image under the trial folder atomically."""
        p = self.root / rel
        atomic_write_bytes(p, _png(np.asarray(img)))
        return p

    def write_thermal(self, rel: str, temp_K: NDArray[np.floating]) -> Path:
        p = self.root / rel
        atomic_write_bytes(p, encode_thermal_png(temp_K))
        return p

    def write_json(self, rel: str, data: dict[str, Any]) -> Path:
        p = self.root / rel
        atomic_write_text(p, json.dumps(to_jsonable(data), indent=2) + "\n")
        return p

    def update_result(self, **fields: Any) -> None:
        """Merge keys into the (still provisional) result and rewrite it atomically."""
        self.result.update(fields)
        self._write_result()

    def _write_result(self) -> None:
        atomic_write_text(
            self.root / "result.json", json.dumps(to_jsonable(self.result), indent=2) + "\n"
        )

    # -- the end ---------------------------------------------------------------------------
    def finalise(self, status: str, reason: str | None = None, **fields: Any) -> dict[str, Any]:
        """Write the final result (``ok`` or ``aborted``) and close every file. Idempotent."""
        if self.finalised:
            return self.result
        if status not in ("ok", "aborted"):
            msg = f"trial status must be 'ok' or 'aborted', got {status!r}"
            raise ValueError(msg)
        self.result.update(fields)
        self.result["status"] = status
        self.result["reason"] = reason
        self._write_result()
        self.finalised = True
        self.close()
        return self.result

    def close(self) -> None:
        for f in (self._session, self._fits, self._rgbd):
            if f is not None:
                f.close()
        self.events.close()


# -- reading ---------------------------------------------------------------------------------
@dataclass
class TrialRecord:
    """A trial folder, read back (any folder :class:`TrialDir` left, finished or not)."""

    root: Path
    info: dict[str, Any]
    result: dict[str, Any]
    events: list[dict[str, Any]]
    fits: list[dict[str, Any]] = field(default_factory=list)
    rgbd: list[dict[str, Any]] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.result.get("status") == "ok"

    @property
    def capture_dir(self) -> Path:
        return self.root / "capture"

    def image(self, rel: str) -> Path:
        return self.root / rel


def read_trial(root: Path | str) -> TrialRecord:
    """Read a trial folder. FormatError if it is not one (no trial.yaml / result.json)."""
    root = Path(root)
    for name in ("trial.yaml", "result.json"):
        if not (root / name).is_file():
            msg = f"{root}: not a trial folder ({name} missing)"
            raise FormatError(msg)
    try:
        info = load_yaml_file(root / "trial.yaml") or {}
        result = json.loads((root / "result.json").read_text(encoding="utf-8"))
    except (yaml.YAMLError, ValueError, OSError) as err:
        msg = f"{root}: unreadable trial.yaml or result.json ({err})"
        raise FormatError(msg) from err
    events = read_events(root / "events.jsonl") if (root / "events.jsonl").is_file() else []
    fits = read_jsonl(root / "fits.jsonl") if (root / "fits.jsonl").is_file() else []
    rgbd_index = root / "rgbd" / "frames.jsonl"
    rgbd = read_jsonl(rgbd_index) if rgbd_index.is_file() else []
    return TrialRecord(root, info, result, events, fits, rgbd)


def find_trials(run_dir: Path | str) -> list[Path]:
    """The trial folders of a run folder (or the folder itself if it is a trial), in order."""
    run_dir = Path(run_dir)
    if (run_dir / "trial.yaml").is_file():
        return [run_dir]
    return sorted(p for p in run_dir.glob("trial-*") if (p / "trial.yaml").is_file())
