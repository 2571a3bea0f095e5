"""Recordings of other tools → a ``flamectl-capture/1`` session.

Reads a ROS 2 bag (sqlite3 or MCAP storage) or a ROS 1 bag with ``rosbags`` (no ROS installation),
or an MCAP file of Foxglove JSON messages (what ``flamectl export --to mcap`` writes): the thermal
image topics (``sensor_msgs/Image`` / ``foxglove.RawImage``, ``mono16``; the camera's optical frame
is the images' ``frame_id``), each camera's calibration on the topic beside its images
(``.../camera_info``: ``sensor_msgs/CameraInfo`` / ``foxglove.CameraCalibration``) and the tf tree
(``/tf``, ``/tf_static``: ``tf2_msgs/TFMessage`` / ``foxglove.FrameTransform``).

Frames pair each first camera's image with the nearest image of every other camera within a
tolerance; ``T_cam_nozzle`` is looked up in the tf tree at the first camera's image time. Images are
read twice (an index pass, then a writing pass holding only images that wait for their partner), so
a long recording never has to fit in memory. ``rosbags`` and ``mcap`` are imported only here.
"""

from __future__ import annotations

import base64
import json
import logging
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flamectl.errors import FormatError
from flamectl.geometry.camera import PinholeCamera
from flamectl.geometry.transforms import matrix_from_quat
from flamectl.io.capture import SessionWriter
from flamectl.io.tf_buffer import TfBuffer

log = logging.getLogger(__name__)

ENCODINGS = {"mono16": 2, "16UC1": 2}  # sensor_msgs/image_encodings.h: both one 16-bit channel
FLAMECTL_META = "flamectl.session"  # MCAP metadata record that flamectl's exporter writes
FLAMECTL_FRAME_TOPIC = "flamectl/frames"  # beside the camera folders: per-frame id, t, labels, keys


def topic_prefix(image_topic: str) -> str:
    """``/trial-001`` of ``/trial-001/cam0/image``; empty for ``/cam0/image``."""
    return image_topic.rsplit("/", 2)[0] if image_topic.count("/") >= 2 else ""


@dataclass(frozen=True)
class ImageMsg:
    """One thermal image as recorded: stamp (ns), optical frame, raw counts."""

    topic: str
    stamp_ns: int
    frame_id: str
    encoding: str
    width: int
    height: int
    decode: Callable[[], NDArray[np.uint16]]


@dataclass
class Recording:
    """Everything but the images: calibrations, tf, flamectl's own per-frame records."""

    camera_info: dict[str, PinholeCamera] = field(default_factory=dict)  # by image topic
    tf: TfBuffer = field(default_factory=TfBuffer)
    meta: dict[str, Any] = field(default_factory=dict)
    frame_records: dict[int, dict[str, Any]] = field(default_factory=dict)  # by stamp (ns)
    topics: set[str] = field(default_factory=set)


def info_topic(image_topic: str) -> str:
    """The camera_info topic beside an image topic (image_transport's convention)."""
    return image_topic.rsplit("/", 1)[0] + "/camera_info" if "/" in image_topic else "camera_info"


def _counts(
    data: bytes | NDArray[np.uint8], width: int, height: int, step: int, big: bool, where: str
) -> NDArray[np.uint16]:
    buf = np.frombuffer(bytes(data), dtype=np.uint8)
    step = step or 2 * width
    if step < 2 * width or buf.size < step * height:
        msg = f"{where}: image data has {buf.size} bytes, expected {step} x {height} for {width}x{height} mono16"
        raise FormatError(msg)
    rows = buf[: step * height].reshape(height, step)[:, : 2 * width]
    return np.ascontiguousarray(rows).view(">u2" if big else "<u2").astype(np.uint16)


def _b64_counts(data: str, width: int, height: int, step: int, where: str) -> NDArray[np.uint16]:
    """Foxglove's JSON encoding carries bytes as base64; RawImage data is little-endian."""
    return _counts(base64.b64decode(data), width, height, step, False, where)


def _info_camera(
    width: int, height: int, K: Any, D: Any, model: str, name: str, where: str
) -> PinholeCamera:
    if model not in ("plumb_bob", "rational_polynomial", ""):
        msg = (
            f"{where}: distortion_model {model!r} is not supported (plumb_bob, rational_polynomial)"
        )
        raise FormatError(msg)
    try:
        return PinholeCamera(
            np.asarray(K, dtype=np.float64).reshape(3, 3),
            np.asarray(D, dtype=np.float64),
            int(width),
            int(height),
            name,
        )
    except (ValueError, TypeError) as err:
        msg = f"{where}: {err}"
        raise FormatError(msg) from err


# --- ROS bags through rosbags ------------------------------------------------------------------


def _ros_reader(path: Path) -> Any:
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    try:
        return AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
    except Exception as err:  # rosbags' ReaderError family, FileNotFoundError
        msg = f"{path}: not a readable ROS bag ({err})"
        raise FormatError(msg) from err


def _ros_stamp(msg: Any) -> int:
    st = msg.header.stamp
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


def _ros_tf(rec: Recording, msg: Any, static: bool) -> None:
    for ts in msg.transforms:
        tr, q = ts.transform.translation, ts.transform.rotation
        T = matrix_from_quat([q.x, q.y, q.z, q.w], [tr.x, tr.y, tr.z])
        rec.tf.add(ts.header.frame_id, ts.child_frame_id, _ros_stamp(ts), T, static)


def _ros_scan(path: Path, image_topics: list[str], rec: Recording) -> Iterator[ImageMsg]:
    """Fill ``rec`` and yield the image topics' messages (data decoded on demand)."""
    with _ros_reader(path) as reader:
        rec.topics = {c.topic for c in reader.connections}
        wanted = (
            set(image_topics)
            | {info_topic(t) for t in image_topics}
            | {"/tf", "/tf_static", "tf", "tf_static"}
        )
        conns = [c for c in reader.connections if c.topic in wanted]
        for conn, _t, raw in reader.messages(connections=conns):
            where = f"{path}: {conn.topic}"
            try:
                msg = reader.deserialize(raw, conn.msgtype)
            except Exception as err:
                msg_ = f"{where}: cannot decode a {conn.msgtype} message ({err})"
                raise FormatError(msg_) from err
            topic = conn.topic
            if topic.lstrip("/") in ("tf", "tf_static"):
                _ros_tf(rec, msg, static=topic.lstrip("/") == "tf_static")
            elif topic in image_topics:
                enc = str(msg.encoding)
                w, h, step, big = (
                    int(msg.width),
                    int(msg.height),
                    int(msg.step),
                    bool(msg.is_bigendian),
                )
                data = msg.data
                yield ImageMsg(
                    topic,
                    _ros_stamp(msg),
                    str(msg.header.frame_id),
                    enc,
                    w,
                    h,
                    partial(_counts, data, w, h, step, big, where),
                )
            else:
                img_topic = next(t for t in image_topics if info_topic(t) == topic)
                if img_topic not in rec.camera_info:
                    # ROS 2 names the fields k, d; ROS 1 K, D
                    K = getattr(msg, "k", None)
                    K = K if K is not None else msg.K
                    D = getattr(msg, "d", None)
                    D = D if D is not None else msg.D
                    rec.camera_info[img_topic] = _info_camera(
                        msg.width, msg.height, K, D, str(msg.distortion_model), img_topic, where
                    )


# --- Foxglove JSON MCAP ------------------------------------------------------------------------


def _fox_stamp(obj: Any) -> int:
    ts = obj.get("timestamp") or {}
    return int(ts.get("sec", 0)) * 1_000_000_000 + int(ts.get("nsec", 0))


def _fox_scan(path: Path, image_topics: list[str], rec: Recording) -> Iterator[ImageMsg]:
    from mcap.reader import make_reader

    with path.open("rb") as f:
        reader = make_reader(f)
        try:
            summary = reader.get_summary()
            if summary is not None:
                rec.topics = {c.topic for c in summary.channels.values()}
            prefix = topic_prefix(image_topics[0])
            frame_topic = f"{prefix}/{FLAMECTL_FRAME_TOPIC}"
            tf_topics = {
                f"{prefix}/tf",
                f"{prefix}/tf_static",
            }  # a run's other trials have their own
            for m in reader.iter_metadata():
                if m.name == FLAMECTL_META and m.metadata.get("topic_prefix", "") == prefix:
                    rec.meta = dict(m.metadata)
            f.seek(0)
            reader = make_reader(f)
            for schema, channel, message in reader.iter_messages(log_time_order=True):
                topic = channel.topic
                where = f"{path}: {topic}"
                if channel.message_encoding != "json":
                    continue
                name = schema.name if schema else ""
                if (
                    topic not in image_topics
                    and name not in ("foxglove.FrameTransform", "foxglove.CameraCalibration")
                    and topic != frame_topic
                ):
                    continue
                try:
                    obj = json.loads(message.data)
                except ValueError as err:
                    msg = f"{where}: message is not JSON ({err})"
                    raise FormatError(msg) from err
                if name == "foxglove.FrameTransform" and topic in tf_topics:
                    tr, q = obj["translation"], obj["rotation"]
                    T = matrix_from_quat(
                        [q["x"], q["y"], q["z"], q["w"]], [tr["x"], tr["y"], tr["z"]]
                    )
                    rec.tf.add(
                        obj["parent_frame_id"],
                        obj["child_frame_id"],
                        _fox_stamp(obj),
                        T,
                        topic.endswith("tf_static"),
                    )
                elif name == "foxglove.CameraCalibration":
                    img_topic = next((t for t in image_topics if info_topic(t) == topic), None)
                    if img_topic is not None and img_topic not in rec.camera_info:
                        rec.camera_info[img_topic] = _info_camera(
                            obj["width"],
                            obj["height"],
                            obj["K"],
                            obj.get("D") or [],
                            obj.get("distortion_model", ""),
                            img_topic,
                            where,
                        )
                elif topic == frame_topic:
                    rec.frame_records[_fox_stamp(obj)] = obj
                elif topic in image_topics:
                    if name != "foxglove.RawImage":
                        msg = (
                            f"{where}: expected foxglove.RawImage images, got {name or 'no schema'}"
                        )
                        raise FormatError(msg)
                    w, h, step = int(obj["width"]), int(obj["height"]), int(obj.get("step", 0))
                    data = obj["data"]
                    yield ImageMsg(
                        topic,
                        _fox_stamp(obj),
                        str(obj.get("frame_id", "")),
                        str(obj.get("encoding", "")),
                        w,
                        h,
                        partial(_b64_counts, data, w, h, step, where),
                    )
        except (KeyError, TypeError) as err:
            msg = f"{path}: a Foxglove message lacks a field ({err})"
            raise FormatError(msg) from err
        except FormatError:
            raise
        except Exception as err:  # mcap's own errors: truncated file, bad magic, bad chunk CRC
            msg = f"{path}: not a readable MCAP file ({type(err).__name__}: {err})"
            raise FormatError(msg) from err


def _is_foxglove_mcap(path: Path) -> bool:
    if not path.is_file() or path.suffix != ".mcap":
        return False
    from mcap.reader import make_reader

    try:
        with path.open("rb") as f:
            summary = make_reader(f).get_summary()
    except Exception as err:
        msg = f"{path}: not a readable MCAP file ({type(err).__name__}: {err})"
        raise FormatError(msg) from err
    if summary is None:
        return False
    return any(c.message_encoding == "json" for c in summary.channels.values())


def scan(path: Path, image_topics: list[str], rec: Recording) -> Iterator[ImageMsg]:
    """The image messages of a recording, in log order; fills ``rec`` as it goes."""
    if not path.exists():
        msg = f"{path}: not found"
        raise FormatError(msg)
    if _is_foxglove_mcap(path):
        return _fox_scan(path, image_topics, rec)
    return _ros_scan(path, image_topics, rec)


# --- pairing and writing -----------------------------------------------------------------------


@dataclass(frozen=True)
class ImportOptions:
    cameras: dict[str, str]  # camera name -> image topic; the first is the reference
    nozzle_frame: str = "nozzle"
    scale_K: float | None = None
    threshold_K: float | None = None
    tolerance_s: float = 0.02
    world_frame: str = "odom"
    body_frame: str = "body"


@dataclass(frozen=True)
class ImportResult:
    frames: int
    unpaired: int
    cameras: dict[str, PinholeCamera]


def _pairs(
    index: dict[str, list[tuple[int, str]]], names: list[str], tol_ns: int
) -> list[dict[str, int]]:
    """For each reference image, the nearest unused image of every other camera within tolerance."""
    ref = names[0]
    order = {n: np.argsort([t for t, _ in index[n]], kind="stable") for n in names[1:]}
    times = {n: np.asarray([index[n][k][0] for k in order[n]], dtype=np.int64) for n in names[1:]}
    used: dict[str, set[int]] = {n: set() for n in names}
    pairs = []
    for i, (t_ref, _) in enumerate(index[ref]):
        pair = {ref: i}
        for n in names[1:]:
            ts = times[n]
            if not ts.size:
                break
            k = int(np.searchsorted(ts, t_ref))  # nearest of the two neighbours in time
            cands = [c for c in (k - 1, k) if 0 <= c < ts.size]
            c = min(cands, key=lambda c: abs(int(ts[c]) - t_ref))
            j = int(order[n][c])
            if abs(int(ts[c]) - t_ref) > tol_ns or j in used[n]:
                break
            pair[n] = j
        if len(pair) == len(names):
            for n, j in pair.items():
                used[n].add(j)
            pairs.append(pair)
    return pairs


def import_recording(
    path: Path, out: Path, opt: ImportOptions, warn: Callable[[str], None] = log.warning
) -> ImportResult:
    """Write ``out`` (a new session folder) from the recording at ``path``."""
    path, out = Path(path), Path(out)
    if out.exists() and any(out.iterdir()):
        msg = f"{out}: exists and is not empty (import writes a new session)"
        raise FormatError(msg)
    names = list(opt.cameras)
    topics = [opt.cameras[n] for n in names]
    cam_of = {t: n for n, t in opt.cameras.items()}
    rec = Recording(tf=TfBuffer(int(opt.tolerance_s * 1e9)))
    # pass 1: the index (stamp, frame_id per camera image), calibration and tf
    index: dict[str, list[tuple[int, str]]] = {n: [] for n in names}
    for im in scan(path, topics, rec):
        if im.encoding not in ENCODINGS:
            msg = f"{path}: {im.topic}: image encoding {im.encoding!r}; expected a 16-bit radiometric image ({', '.join(ENCODINGS)})"
            raise FormatError(msg)
        index[cam_of[im.topic]].append((im.stamp_ns, im.frame_id))
    for n, t in opt.cameras.items():
        if t not in rec.topics:
            msg = f"{path}: topic {t!r} (camera {n}) is not in the recording (has {', '.join(sorted(rec.topics))})"
            raise FormatError(msg)
        if t not in rec.camera_info:
            msg = f"{path}: {info_topic(t)}: no camera_info for camera {n} beside {t}"
            raise FormatError(msg)
        if not index[n]:
            msg = f"{path}: {t}: no images"
            raise FormatError(msg)
    pairs = _pairs(index, names, int(opt.tolerance_s * 1e9))
    if not pairs:
        msg = f"{path}: no image of {', '.join(topics[1:])} within {opt.tolerance_s} s of one of {topics[0]}"
        raise FormatError(msg)
    # the poses of every frame, before a file is written: a broken tf tree is one error, no half session
    frame_poses = []
    for pair in pairs:
        t_ns = index[names[0]][pair[names[0]]][0]
        poses = {n: rec.tf.lookup(index[n][j][1], opt.nozzle_frame, t_ns) for n, j in pair.items()}
        extra: dict[str, Any] = {}
        gravity = None
        if rec.tf.connects(opt.world_frame, opt.nozzle_frame):
            R_world_nozzle = rec.tf.lookup(opt.world_frame, opt.nozzle_frame, t_ns)[:3, :3]
            gravity = R_world_nozzle.T @ np.array([0.0, 0.0, -1.0])  # world +Z is up (REP 105)
        if rec.tf.connects(opt.world_frame, opt.body_frame):
            T = rec.tf.lookup(opt.world_frame, opt.body_frame, t_ns)
            extra["T_odom_body"] = np.round(T, 9).tolist()
        frame_poses.append((t_ns, poses, gravity, extra))
    meta = rec.meta
    scale = opt.scale_K if opt.scale_K is not None else float(meta.get("thermal_scale_K", 0.01))
    threshold = (
        opt.threshold_K if opt.threshold_K is not None else float(meta.get("threshold_K", 373.15))
    )
    cameras = {
        n: PinholeCamera(
            rec.camera_info[opt.cameras[n]].K,
            rec.camera_info[opt.cameras[n]].dist,
            rec.camera_info[opt.cameras[n]].width,
            rec.camera_info[opt.cameras[n]].height,
            n,
        )
        for n in names
    }
    # pass 2: the images, each pair written as soon as it is complete and all before it are
    want = {(n, j): k for k, pair in enumerate(pairs) for n, j in pair.items()}
    waiting: dict[int, dict[str, NDArray[np.uint16]]] = {}
    seen = dict.fromkeys(names, -1)
    next_k = 0
    extra_meta = {
        "source": {
            "recording": str(path),
            "topics": dict(opt.cameras),
            "nozzle_frame": opt.nozzle_frame,
        }
    }
    if "start_time_utc" in meta:
        extra_meta["start_time_utc"] = meta["start_time_utc"]
    with SessionWriter(out, cameras, threshold, scale, extra_meta=extra_meta) as writer:
        for im in scan(path, topics, Recording(tf=TfBuffer())):
            n = cam_of[im.topic]
            seen[n] += 1
            k = want.get((n, seen[n]))
            if k is None:
                continue
            counts = im.decode()
            cam = cameras[n]
            if counts.shape != (cam.height, cam.width):
                msg = f"{path}: {im.topic}: image of {counts.shape[1]}x{counts.shape[0]}, camera_info says {cam.width}x{cam.height}"
                raise FormatError(msg)
            waiting.setdefault(k, {})[n] = counts
            while next_k in waiting and len(waiting[next_k]) == len(names):
                imgs = waiting.pop(next_k)
                t_ns, poses, gravity, extra = frame_poses[next_k]
                fr = rec.frame_records.get(t_ns, {})
                writer.add(
                    {c: imgs[c].astype(np.float64) * scale for c in names},
                    poses,
                    float(fr["t"]) if "t" in fr else t_ns * 1e-9,
                    gravity_nozzle=np.asarray(fr["gravity_nozzle"])
                    if fr.get("gravity_nozzle") is not None
                    else gravity,
                    labels=fr.get("labels"),
                    frame_id=str(fr["id"]) if "id" in fr else None,
                    extra={**extra, **(fr.get("extra") or {})},
                )
                next_k += 1
    unpaired = sum(len(v) for v in index.values()) - len(names) * len(pairs)
    if unpaired:
        warn(f"{unpaired} image(s) had no partner within {opt.tolerance_s} s and were left out")
    return ImportResult(len(pairs), unpaired, cameras)
