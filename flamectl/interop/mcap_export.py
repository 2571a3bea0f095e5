"""A capture session, a trial folder or a run of trials → one MCAP file for Foxglove.

Topics (``P`` is empty for a session or a trial, ``/trial-NNN`` per trial of a run):

| topic | schema | one message per |
|---|---|---|
| ``P/camN/image`` | foxglove.RawImage (mono16; K = count × ``thermal_scale_K``, channel metadata) | frame and camera |
| ``P/camN/camera_info`` | foxglove.CameraCalibration | frame and camera |
| ``P/tf`` | foxglove.FrameTransform: nozzle → camN, odom → body and body → nozzle where recorded, odom → rgbd | frame and edge |
| ``P/flamectl/frames`` | flamectl.Frame (id, t, labels, gravity, the frame's other keys) | frame |
| ``P/flame/MODEL`` | foxglove.SceneUpdate, the fitted tube as a triangle list in ``nozzle`` | fit record without error |
| ``P/flame/fused_MODEL`` | foxglove.SceneUpdate, the burn's fused tube | fused record without error |
| ``P/events`` | foxglove.Log | line of events.jsonl |
| ``P/rgbd/color``, ``P/rgbd/depth``, ``P/rgbd/camera_info`` | CompressedImage (the PNG as recorded), RawImage 16UC1 (mm), CameraCalibration | RGB-D frame |
| ``P/weeds``, ``P/hotspots`` | foxglove.SceneUpdate in ``odom`` | located weed / measured hot spot |

Log times are the robot clock of the recording (seconds → ns); the trials of a run are placed on
one axis by their wall-clock start (``trial_start``'s ``wall``). Metadata record
``flamectl.session`` per session: ``threshold_K``, ``thermal_scale_K``, ``start_time_utc``, the
topic prefix. The file is written to a temporary name and renamed: never half a file.
"""

from __future__ import annotations

import heapq
import json
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import cv2
import numpy as np

from flamectl.errors import FormatError
from flamectl.geometry.transforms import matrix_from_quat, quat_from_matrix
from flamectl.interop import foxglove as fx
from flamectl.io.atomic import atomic_write, read_jsonl
from flamectl.io.calibfile import parse_camera_block
from flamectl.io.capture import Frame, Session

FLAMECTL_META = "flamectl.session"

# (log time ns, tie-break, topic, schema name, message)
Msg = tuple[int, int, str, str, dict[str, Any]]


@dataclass
class ExportSummary:
    """What went into the file: message count per topic."""

    path: Path
    kind: str
    counts: dict[str, int] = field(default_factory=dict)


def _ns(t: float) -> int:
    return round(float(t) * 1e9)


def _counts_png(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None or img.dtype != np.uint16 or img.ndim != 2:
        msg = f"{path}: expected a single-channel 16-bit PNG"
        raise FormatError(msg)
    return img


def _nozzle_cam(T_cam_nozzle: np.ndarray) -> np.ndarray:
    """``T_nozzle_cam`` of a recorded (9-digit, so not exactly orthonormal) ``T_cam_nozzle``: the
    rotation made exactly the quaternion's first, so that inverting what a reader rebuilds from
    the quaternion gives back the recorded translation, not one off by the rounding's skew."""
    R = matrix_from_quat(quat_from_matrix(T_cam_nozzle))[:3, :3]
    T = np.eye(4)
    T[:3, :3] = R.T
    T[:3, 3] = -R.T @ T_cam_nozzle[:3, 3]
    return T


def _arr(x: Any) -> np.ndarray | None:
    if x is None:
        return None
    a = np.asarray(x, dtype=np.float64)
    return a if a.shape == (4, 4) else None


# --- sources, each a time-ordered generator -----------------------------------------------------


def _frame_msgs(s: Session, frames: list[Frame], p: str, off: int) -> Iterator[Msg]:
    for f in sorted(frames, key=lambda f: f.t):
        t = off + _ns(f.t)
        for cam in f.images:
            if cam not in s.cameras:
                continue
            yield (
                t,
                0,
                f"{p}/{cam}/camera_info",
                "foxglove.CameraCalibration",
                fx.camera_calibration(t, cam, s.cameras[cam]),
            )
            yield (
                t,
                1,
                f"{p}/tf",
                "foxglove.FrameTransform",
                fx.frame_transform(t, "nozzle", cam, _nozzle_cam(f.T_cam_nozzle[cam])),
            )
        T_ob, T_bn = _arr(f.extra.get("T_odom_body")), _arr(f.extra.get("T_body_nozzle"))
        if T_ob is not None:
            yield (
                t,
                1,
                f"{p}/tf",
                "foxglove.FrameTransform",
                fx.frame_transform(t, "odom", "body", T_ob),
            )
        if T_bn is not None:
            yield (
                t,
                1,
                f"{p}/tf",
                "foxglove.FrameTransform",
                fx.frame_transform(t, "body", "nozzle", T_bn),
            )
        rec = {
            "timestamp": fx.stamp(t),
            "id": f.id,
            "t": f.t,
            "labels": f.labels,
            "gravity_nozzle": None if f.gravity_nozzle is None else f.gravity_nozzle.tolist(),
            "extra": f.extra,
        }
        yield t, 2, f"{p}/flamectl/frames", "flamectl.Frame", rec
        for cam in f.images:
            if cam in s.cameras:
                yield (
                    t,
                    3,
                    f"{p}/{cam}/image",
                    "foxglove.RawImage",
                    fx.raw_image_mono16(t, cam, _counts_png(f.images[cam])),
                )


def _fit_msgs(
    records: list[dict[str, Any]], times: dict[str, int], topic: str, key: str
) -> Iterator[Msg]:
    out = []
    for rec in records:
        if "error" in rec or "center" not in rec or str(rec.get(key)) not in times:
            continue
        t = times[str(rec[key])]
        meta = {
            k: rec[k]
            for k in ("id", "burn", "model", "stage", "alpha", "beta", "r")
            if rec.get(k) is not None
        }
        for cam, sc in (rec.get("score") or {}).items():
            meta[f"iou_{cam}"] = f"{sc.get('iou', float('nan')):.4f}"
        out.append(
            (
                t,
                4,
                topic,
                "foxglove.SceneUpdate",
                fx.flame_entity(t, f"flame-{rec[key]}", rec["center"], rec["radius"], meta),
            )
        )
    yield from sorted(out, key=lambda m: m[0])


_LEVELS = {
    "aborted": fx.LOG_ERROR,
    "interlock": fx.LOG_WARNING,
    "torch_warning": fx.LOG_WARNING,
    "target_rejected": fx.LOG_WARNING,
}


def _event_msgs(events: list[dict[str, Any]], p: str, off: int) -> Iterator[Msg]:
    last = 0
    for ev in events:
        t = max(off + _ns(ev.get("t", 0.0) or 0.0), last)  # a log never runs backwards
        last = t
        name = str(ev.get("event", "event"))
        rest = {k: v for k, v in ev.items() if k not in ("t", "event")}
        level = _LEVELS.get(
            name, fx.LOG_ERROR if "error" in name or "fail" in name else fx.LOG_INFO
        )
        yield (
            t,
            5,
            f"{p}/events",
            "foxglove.Log",
            fx.log_message(
                t,
                level,
                f"{name} {json.dumps(rest, sort_keys=True, default=str)}",
                f"flamectl.{name}",
            ),
        )


def _rgbd_msgs(folder: Path, p: str, off: int) -> Iterator[Msg]:
    frames = folder / "frames.jsonl"
    if not frames.is_file():
        return
    for rec in sorted(read_jsonl(frames), key=lambda r: float(r.get("t", 0.0))):
        t = off + _ns(rec.get("t", 0.0))
        root = folder.parent
        where = f"{frames}: frame {rec.get('id')}"
        if isinstance(rec.get("camera"), dict):
            cam = parse_camera_block(rec["camera"], f"{where}: camera", "rgbd")
            yield (
                t,
                0,
                f"{p}/rgbd/camera_info",
                "foxglove.CameraCalibration",
                fx.camera_calibration(t, "rgbd", cam),
            )
        T = _arr(rec.get("T_odom_rgbd"))
        if T is not None:
            yield (
                t,
                1,
                f"{p}/tf",
                "foxglove.FrameTransform",
                fx.frame_transform(t, "odom", "rgbd", T),
            )
        if rec.get("color"):
            color = root / str(rec["color"])
            try:
                data = color.read_bytes()
            except OSError as err:
                msg = f"{where}: color: {color} cannot be read ({err.strerror or err})"
                raise FormatError(msg) from err
            yield (
                t,
                3,
                f"{p}/rgbd/color",
                "foxglove.CompressedImage",
                fx.compressed_image(t, "rgbd", data, "png"),
            )
        if rec.get("depth"):
            yield (
                t,
                3,
                f"{p}/rgbd/depth",
                "foxglove.RawImage",
                fx.raw_image(t, "rgbd", _counts_png(root / str(rec["depth"])), "16UC1"),
            )


def _read_json(path: Path) -> dict[str, Any] | None:
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (ValueError, OSError) as err:
        msg = f"{path}: not readable JSON ({err})"
        raise FormatError(msg) from err
    return data if isinstance(data, dict) else None


def _verify_msgs(trial: Path, events: list[dict[str, Any]], p: str, off: int) -> Iterator[Msg]:
    """The located weed and the measured hot spots (sighting burn, then the verification)."""
    t_of = {str(e.get("event")): off + _ns(e.get("t", 0.0) or 0.0) for e in events}
    out: list[Msg] = []
    res = _read_json(trial / "result.json") or {}
    ver = _read_json(trial / "verify" / "verify.json") or {}
    if res.get("weed_center_odom") is not None:
        t = t_of.get("weed_located", t_of.get("verified", off))
        d = 2 * float(ver.get("weed_radius_m") or 0.05)
        out.append(
            (
                t,
                6,
                f"{p}/weeds",
                "foxglove.SceneUpdate",
                fx.marker_entity(
                    t,
                    "weed",
                    "odom",
                    res["weed_center_odom"],
                    d,
                    (0.1, 0.8, 0.1, 0.7),
                    "cylinders",
                    {"bbox": json.dumps(res.get("weed_bbox"))},
                ),
            )
        )
    for name, t_key in (("sighting_verify.json", "aim"), ("verify.json", "verified")):
        v = _read_json(trial / "verify" / name)
        if v and v.get("hotspot_center_odom") is not None:
            t = t_of.get(t_key, t_of.get("verified", off))
            meta: dict[str, str] = {
                k: str(v[k]) for k in ("precision", "center_offset_cm", "hot_px") if k in v
            }
            out.append(
                (
                    t,
                    6,
                    f"{p}/hotspots",
                    "foxglove.SceneUpdate",
                    fx.marker_entity(
                        t,
                        name.removesuffix(".json"),
                        "odom",
                        v["hotspot_center_odom"],
                        0.03,
                        (1.0, 0.1, 0.1, 0.8),
                        "spheres",
                        meta,
                    ),
                )
            )
    yield from sorted(out, key=lambda m: m[0])


# --- units: a session, a trial, a run ------------------------------------------------------------


@dataclass
class _Unit:
    prefix: str
    offset_ns: int
    sources: list[Iterator[Msg]]
    meta: dict[str, str]
    channel_meta: dict[str, dict[str, str]]


def _session_unit(
    root: Path, p: str, off: int, fits: Iterable[Path], fused: Iterable[Path]
) -> _Unit:
    s = Session.open(root)
    frames = s.frame_list()
    times = {f.id: off + _ns(f.t) for f in frames}
    sources: list[Iterator[Msg]] = [_frame_msgs(s, frames, p, off)]
    for path in fits:
        recs = read_jsonl(path)
        models = {str(r.get("model")) for r in recs if r.get("model")}
        for m in sorted(models):
            sources.append(
                _fit_msgs([r for r in recs if r.get("model") == m], times, f"{p}/flame/{m}", "id")
            )
    for path in fused:
        recs = read_jsonl(path)
        # a burn is shown when its last frame is
        burn_t = {
            str(r["burn"]): max(times.get(str(i), off) for i in r.get("frames") or [""])
            for r in recs
            if "burn" in r
        }
        for m in sorted({str(r.get("model")) for r in recs if r.get("model")}):
            sources.append(
                _fit_msgs(
                    [r for r in recs if r.get("model") == m], burn_t, f"{p}/flame/fused_{m}", "burn"
                )
            )
    meta = {
        "threshold_K": repr(s.threshold_K),
        "thermal_scale_K": repr(s.thermal_scale_K),
        "topic_prefix": p,
        "source": str(root),
    }
    if s.meta.get("start_time_utc"):
        meta["start_time_utc"] = str(s.meta["start_time_utc"])
    chan = {
        f"{p}/{c}/image": {
            "thermal_scale_K": repr(s.thermal_scale_K),
            "unit": "K = count * thermal_scale_K",
        }
        for c in s.cameras
    }
    return _Unit(p, off, sources, meta, chan)


def _trial_unit(trial: Path, p: str, off: int) -> _Unit:
    cap = trial / "capture"
    if not (cap / "session.yaml").is_file():
        msg = f"{trial}: capture/session.yaml: not found (a trial folder holds its capture session)"
        raise FormatError(msg)
    fits = [trial / "fits.jsonl"] if (trial / "fits.jsonl").is_file() else []
    unit = _session_unit(
        cap, p, off, fits, sorted(cap.glob("fused-*.jsonl")) + sorted(trial.glob("fused-*.jsonl"))
    )
    events = read_jsonl(trial / "events.jsonl") if (trial / "events.jsonl").is_file() else []
    unit.sources += [
        _event_msgs(events, p, off),
        _rgbd_msgs(trial / "rgbd", p, off),
        _verify_msgs(trial, events, p, off),
    ]
    return unit


def _trial_wall(trial: Path) -> float | None:
    path = trial / "events.jsonl"
    if not path.is_file():
        return None
    for ev in read_jsonl(path):
        if ev.get("event") == "trial_start" and isinstance(ev.get("wall"), int | float):
            return float(ev["wall"]) - float(ev.get("t", 0.0) or 0.0)
    return None


def kind_of(path: Path) -> str:
    """``session``, ``trial`` or ``run``; a FormatError for anything else."""
    if (path / "session.yaml").is_file():
        return "session"
    if (path / "result.json").is_file() or (path / "capture" / "session.yaml").is_file():
        return "trial"
    if (path / "run.json").is_file() or any(path.glob("trial-*/capture/session.yaml")):
        return "run"
    msg = f"{path}: not a capture session (session.yaml), a trial folder (result.json, capture/) or a run of trials (run.json, trial-*/)"
    raise FormatError(msg)


def _units(path: Path) -> tuple[str, list[_Unit]]:
    kind = kind_of(path)
    if kind == "session":
        fits = sorted(path.glob("fits*.jsonl"))
        return kind, [_session_unit(path, "", 0, fits, sorted(path.glob("fused*.jsonl")))]
    if kind == "trial":
        return kind, [_trial_unit(path, "", 0)]
    trials = sorted(t for t in path.glob("trial-*") if (t / "capture" / "session.yaml").is_file())
    if not trials:
        msg = f"{path}: the run has no trial folder with a capture session"
        raise FormatError(msg)
    walls = [_trial_wall(t) for t in trials]
    t0 = min((w for w in walls if w is not None), default=0.0)
    units, prev_end = [], 0
    for t, w in zip(trials, walls, strict=True):
        # trials without a start time follow the previous one: an axis that never runs backwards
        off = max(_ns(w - t0) if w is not None else prev_end, prev_end)
        units.append(_trial_unit(t, f"/{t.name}", off))
        prev_end = (
            off
            + _ns(max((f.t for f in Session.open(t / "capture").frame_list()), default=0.0))
            + 1_000_000_000
        )
    return kind, units


def export_mcap(path: Path, out: Path) -> ExportSummary:
    """Write ``out`` from the session, trial or run at ``path``; returns the message counts."""
    from mcap.writer import Writer

    path, out = Path(path), Path(out)
    kind, units = _units(path)
    summary = ExportSummary(out, kind)

    def write(f: IO[bytes]) -> None:
        w = Writer(f)
        w.start(profile="", library="flamectl")
        schemas: dict[str, int] = {}
        channels: dict[str, int] = {}
        chan_meta = {k: v for u in units for k, v in u.channel_meta.items()}
        for u in units:
            w.add_metadata(FLAMECTL_META, u.meta)
        merged = heapq.merge(*[src for u in units for src in u.sources], key=lambda m: (m[0], m[1]))
        for seq, (t, _order, topic, schema, msg) in enumerate(merged):
            if schema not in schemas:
                schemas[schema] = w.register_schema(
                    name=schema, encoding="jsonschema", data=json.dumps(fx.SCHEMAS[schema]).encode()
                )
            if topic not in channels:
                channels[topic] = w.register_channel(
                    topic=topic,
                    message_encoding="json",
                    schema_id=schemas[schema],
                    metadata=chan_meta.get(topic, {}),
                )
            data = json.dumps(msg, separators=(",", ":"), default=_jsonable).encode()
            w.add_message(
                channel_id=channels[topic], log_time=t, publish_time=t, data=data, sequence=seq
            )
            summary.counts[topic] = summary.counts.get(topic, 0) + 1
        w.finish()

    atomic_write(out, write)
    return summary


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    msg = f"cannot write {type(obj).__name__} as JSON"
    raise TypeError(msg)


__all__ = ["ExportSummary", "export_mcap", "kind_of"]
