"""Capture sessions in the ``flamectl-capture/1`` format (``shared/spec/capture-format.md``).

Reader: :class:`Session` (lazy frame iteration; images as float32 Kelvin). Writer:
:class:`SessionWriter` (images written atomically, each frame line fsync'd *after* its images, so a
crash leaves a readable session whose every listed frame has its images). Unknown keys are kept
(``Frame.extra``) and ignored.
"""

from __future__ import annotations

import datetime as _dt
import logging
import os
import stat
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from flamectl.errors import CalibrationError, FormatError, GeometryError
from flamectl.geometry.camera import PinholeCamera
from flamectl.geometry.transforms import check_transform
from flamectl.io.atomic import JsonlAppender, atomic_write_text, read_jsonl
from flamectl.io.calibfile import camera_block, parse_camera_block
from flamectl.io.paths import OutsideFolder, resolve_inside
from flamectl.io.thermal import DEFAULT_SCALE_K, read_thermal_png, write_thermal_png
from flamectl.io.yamlfile import read_yaml_mapping, short_repr

log = logging.getLogger(__name__)

FORMAT = "flamectl-capture/1"


@dataclass(frozen=True, eq=False)
class Frame:
    """One synchronised multi-view frame of a session.

    Attributes
    ----------
    id : str
    t : float
        Capture time, seconds.
    images : dict[str, Path]
        Absolute image path per camera name.
    T_cam_nozzle : dict[str, ndarray (4, 4)]
        Each camera's pose relative to the nozzle {H}: maps nozzle-frame points into that camera.
    gravity_nozzle : ndarray (3,) or None
        Unit gravity direction in {H}.
    labels : dict[str, Any]
    """

    id: str
    t: float
    images: dict[str, Path]
    T_cam_nozzle: dict[str, NDArray[np.float64]]
    gravity_nozzle: NDArray[np.float64] | None = None
    labels: dict[str, Any] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)
    scale_K: float = DEFAULT_SCALE_K
    shapes: dict[str, tuple[int, int]] = field(default_factory=dict)

    @property
    def wind(self) -> str | None:
        w = self.labels.get("wind")
        return str(w) if w is not None else None

    def load_image(self, cam: str) -> NDArray[np.float32]:
        """Temperatures (Kelvin, float32, shape (height, width)) of one camera's image."""
        if cam not in self.images:
            msg = f"frame {self.id}: no image for camera {cam!r}"
            raise FormatError(msg)
        return read_thermal_png(self.images[cam], self.scale_K, self.shapes.get(cam))


def _finite_number(x: Any) -> bool:
    """A finite int/float (not a bool; huge ints that overflow a float are not finite)."""
    if not isinstance(x, int | float) or isinstance(x, bool):
        return False
    try:
        return bool(np.isfinite(float(x)))
    except OverflowError:
        return False


class _Resolver:
    """:func:`resolve_inside` of ``root`` for the many image names of a frame list: the folder's
    and each image directory's real path are resolved once, then a name costs one ``lstat``. A
    name whose last part is a symlink, ``.`` or ``..``, or that lands outside, takes the full
    resolution (and its error message)."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.base = os.path.realpath(root)
        self.dirs: dict[str, str] = {}

    def __call__(self, text: str) -> Path:
        head, leaf = os.path.split(text)
        if "\x00" in text or leaf in ("", ".", ".."):
            return resolve_inside(self.root, text)
        real_dir = self.dirs.get(head)
        if real_dir is None:
            real_dir = self.dirs[head] = os.path.realpath(os.path.join(self.base, head))
        real = os.path.join(real_dir, leaf)
        try:
            if stat.S_ISLNK(os.lstat(real).st_mode):
                return resolve_inside(self.root, text)
        except OSError:  # missing: the real path keeps the name, as realpath does
            pass
        if not real.startswith(self.base + os.sep) or real == self.base:
            return resolve_inside(self.root, text)
        return Path(real)


def _parse_frame(
    rec: Mapping[str, Any],
    root: Path,
    where: str,
    scale_K: float,
    shapes: dict[str, tuple[int, int]],
    resolve: Callable[[str], Path] | None = None,
) -> Frame:
    try:
        fid = str(rec["id"])
        images_raw = rec["images"]
        poses_raw = rec["T_cam_nozzle"]
    except KeyError as err:
        msg = f"{where}: missing key {short_repr(err.args[0])}"
        raise FormatError(msg) from err
    if not isinstance(images_raw, dict) or not isinstance(poses_raw, dict):
        msg = f"{where}: 'images' and 'T_cam_nozzle' must be mappings by camera name"
        raise FormatError(msg)
    poses: dict[str, NDArray[np.float64]] = {}
    for cam, T in poses_raw.items():
        try:
            poses[str(cam)] = check_transform(
                np.asarray(T, dtype=np.float64), f"{where}: T_cam_nozzle.{cam}"
            )
        except (TypeError, ValueError, OverflowError) as err:
            if isinstance(err, GeometryError):
                raise FormatError(str(err)) from err
            msg = f"{where}: T_cam_nozzle.{cam}: expected a 4x4 matrix of numbers"
            raise FormatError(msg) from err
    g = rec.get("gravity_nozzle")
    gravity = None
    if g is not None:
        try:
            gravity = np.asarray(g, dtype=np.float64).reshape(3)
        except (TypeError, ValueError, OverflowError) as err:
            msg = f"{where}: gravity_nozzle: expected 3 numbers"
            raise FormatError(msg) from err
        n = float(np.linalg.norm(gravity))
        if not np.isfinite(n) or n < 1e-9:
            msg = f"{where}: gravity_nozzle: expected a finite non-zero vector"
            raise FormatError(msg)
        gravity = gravity / n
    t = rec.get("t", 0.0)
    if not _finite_number(t):
        msg = f"{where}: t: expected a finite number of seconds, got {short_repr(t)}"
        raise FormatError(msg)
    images: dict[str, Path] = {}
    for c, p in images_raw.items():
        try:  # inside the session folder only (symlinks included), never ../ or /etc/...
            images[str(c)] = resolve(str(p)) if resolve else resolve_inside(root, str(p))
        except OutsideFolder as err:
            msg = f"{where}: images.{short_repr(c)}: {err}"
            raise FormatError(msg) from err
        except (ValueError, OSError) as err:
            msg = f"{where}: images.{short_repr(c)}: bad path ({err})"
            raise FormatError(msg) from err
    labels = rec.get("labels") or {}
    known = {"id", "t", "images", "T_cam_nozzle", "gravity_nozzle", "labels"}
    return Frame(
        id=fid,
        t=float(t),
        images=images,
        T_cam_nozzle=poses,
        gravity_nozzle=gravity,
        labels=dict(labels) if isinstance(labels, dict) else {},
        extra={k: v for k, v in rec.items() if k not in known},
        scale_K=scale_K,
        shapes=shapes,
    )


class Session:
    """A capture session folder, opened for reading.

    Use :meth:`open`; frames are parsed lazily by :meth:`frames` (a truncated last line is skipped
    with a warning).
    """

    def __init__(
        self,
        root: Path,
        cameras: dict[str, PinholeCamera],
        threshold_K: float,
        thermal_scale_K: float,
        frames_file: Path,
        meta: dict[str, Any],
    ) -> None:
        self.root = root
        self.cameras = cameras
        self.threshold_K = threshold_K
        self.thermal_scale_K = thermal_scale_K
        self.frames_file = frames_file
        self.meta = meta

    @classmethod
    def open(cls, root: Path | str) -> Session:
        root = Path(root)
        meta_path = root / "session.yaml"
        meta = read_yaml_mapping(
            meta_path, FormatError, f"not found (is {root} a capture session folder?)"
        )
        fmt = meta.get("format")
        if fmt != FORMAT:
            msg = f"{meta_path}: format: expected {FORMAT!r}, got {short_repr(fmt)}"
            raise FormatError(msg)
        thr = meta.get("threshold_K")
        if not _finite_number(thr) or thr <= 0:
            msg = f"{meta_path}: threshold_K: expected a positive temperature in Kelvin, got {short_repr(thr)}"
            raise FormatError(msg)
        scale = meta.get("thermal_scale_K", DEFAULT_SCALE_K)
        if not _finite_number(scale) or not scale > 0:
            msg = f"{meta_path}: thermal_scale_K: expected a finite positive number, got {short_repr(scale)}"
            raise FormatError(msg)
        cams_raw = meta.get("cameras")
        if not isinstance(cams_raw, dict) or not cams_raw:
            msg = f"{meta_path}: cameras: expected a mapping of camera name -> camera block"
            raise FormatError(msg)
        cameras: dict[str, PinholeCamera] = {}
        for name, block in cams_raw.items():
            try:
                cameras[str(name)] = parse_camera_block(
                    block, f"{meta_path}: cameras.{name}", str(name)
                )
            except CalibrationError as err:
                raise FormatError(str(err)) from err
        try:
            frames_file = resolve_inside(root, str(meta.get("frames", "frames.jsonl")))
        except (OutsideFolder, ValueError, OSError) as err:
            msg = f"{meta_path}: frames: {err}"
            raise FormatError(msg) from err
        return cls(root, cameras, float(thr), float(scale), frames_file, meta)

    def frames(
        self,
        on_error: Callable[[str], None] | None = None,
        warn: Callable[[str], None] | None = None,
    ) -> Iterator[Frame]:
        """Iterate over the frames in file order.

        A malformed (not merely truncated) frame line raises FormatError, unless ``on_error`` is
        given: then it is called with the message and the line is skipped (lenient readers such
        as the report). ``warn`` receives the skipped-truncated-line warnings (default: logged).
        """
        if not self.frames_file.is_file():
            msg = f"{self.frames_file}: not found"
            raise FormatError(msg)
        shapes = {n: c.shape for n, c in self.cameras.items()}
        records = read_jsonl(self.frames_file, warn=warn or log.warning)
        resolve = _Resolver(self.root)
        for i, rec in enumerate(records):
            try:
                frame = _parse_frame(
                    rec,
                    self.root,
                    f"{self.frames_file}: frame {rec.get('id', i + 1)}",
                    self.thermal_scale_K,
                    shapes,
                    resolve,
                )
            except FormatError as err:
                if on_error is None:
                    raise
                on_error(str(err))
                continue
            yield frame

    def frame_list(self) -> list[Frame]:
        return list(self.frames())

    def __len__(self) -> int:
        return len(read_jsonl(self.frames_file)) if self.frames_file.is_file() else 0


class SessionWriter:
    """Append-only, crash-safe writer of a capture session.

    ``session.yaml`` is written (atomically) on creation; each :meth:`add` writes the images
    atomically, then appends and fsyncs the frame line. Opening an existing session appends to it.
    """

    def __init__(
        self,
        root: Path | str,
        cameras: Mapping[str, PinholeCamera],
        threshold_K: float,
        thermal_scale_K: float = DEFAULT_SCALE_K,
        extra_meta: Mapping[str, Any] | None = None,
    ) -> None:
        self.root = Path(root)
        self.cameras = dict(cameras)
        self.scale_K = thermal_scale_K
        (self.root / "thermal").mkdir(parents=True, exist_ok=True)
        meta_path = self.root / "session.yaml"
        if not meta_path.exists():
            meta: dict[str, Any] = {
                "format": FORMAT,
                "threshold_K": float(threshold_K),
                "thermal_scale_K": float(thermal_scale_K),
                "cameras": {n: camera_block(c) for n, c in self.cameras.items()},
                "frames": "frames.jsonl",
                # wall clock of the session's start, for aligning it with other recordings
                # (docs/capture-format-extensions.md); readers that do not know it ignore it
                "start_time_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="milliseconds"),
            }
            if extra_meta:
                meta.update(dict(extra_meta))
            atomic_write_text(
                meta_path, yaml.safe_dump(meta, sort_keys=False, default_flow_style=None)
            )
        else:
            # appending at another scale would silently mis-scale the old or the new images 10x
            on_disk = read_yaml_mapping(meta_path, FormatError, "not found").get(
                "thermal_scale_K", DEFAULT_SCALE_K
            )
            if on_disk != thermal_scale_K:
                msg = (
                    f"{meta_path}: thermal_scale_K: the session records at {short_repr(on_disk)} K"
                    f" per count, this recording at {thermal_scale_K:g} (a camera's low_gain"
                    " changed?): record into a new session"
                )
                raise FormatError(msg)
        self._lines = JsonlAppender(self.root / "frames.jsonl")
        self.count = len(read_jsonl(self.root / "frames.jsonl"))

    def add(
        self,
        images_K: Mapping[str, NDArray[np.floating]],
        T_cam_nozzle: Mapping[str, NDArray[np.floating]],
        t: float,
        gravity_nozzle: NDArray[np.floating] | None = None,
        labels: Mapping[str, Any] | None = None,
        frame_id: str | None = None,
        extra: Mapping[str, Any] | None = None,
        T_odom_body: NDArray[np.floating] | None = None,
        T_body_nozzle: NDArray[np.floating] | None = None,
    ) -> str:
        """Record one frame; returns its id. Images are Kelvin arrays per camera name.

        ``T_odom_body`` (base odometry) and ``T_body_nozzle`` (arm chain) at the frame's time are
        optional extension fields (docs/capture-format-extensions.md): with them a reader can
        place the frame in the robot's transform tree.
        """
        fid = frame_id or f"{self.count + 1:06d}"
        rel: dict[str, str] = {}
        for cam, img in images_K.items():
            r = f"thermal/{fid}_{cam}.png"
            write_thermal_png(self.root / r, img, self.scale_K)
            rel[cam] = r
        rec: dict[str, Any] = {
            "id": fid,
            "t": round(float(t), 6),
            "images": rel,
            "T_cam_nozzle": {
                c: np.round(np.asarray(T, dtype=np.float64), 9).tolist()
                for c, T in T_cam_nozzle.items()
            },
        }
        if gravity_nozzle is not None:
            rec["gravity_nozzle"] = np.round(
                np.asarray(gravity_nozzle, dtype=np.float64), 9
            ).tolist()
        for key, T in (("T_odom_body", T_odom_body), ("T_body_nozzle", T_body_nozzle)):
            if T is not None:
                rec[key] = np.round(np.asarray(T, dtype=np.float64), 9).tolist()
        if labels:
            rec["labels"] = dict(labels)
        if extra:
            rec.update(dict(extra))
        self._lines.append(rec)
        self.count += 1
        return fid

    def close(self) -> None:
        self._lines.close()

    def __enter__(self) -> SessionWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
