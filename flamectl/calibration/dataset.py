"""Hand-eye datasets (``flamectl-handeye/1``): board images + arm forward kinematics, crash-safe.

```
DATASET/
  dataset.yaml     format, camera, mode, board, intrinsics (camera block), planned poses, seed
  poses.jsonl      one line per recorded pose: {"id", "index", "image", "T_arm_ee", "q", "t"}
  images/000000.png ...
```
Each image is written atomically *before* its line is appended (fsync'd), so after a crash every
line names a complete image; a truncated last line is skipped with a warning. Re-running
``calibrate collect`` on the folder resumes at the first pose index not yet recorded.
Thermal images are 16-bit radiometric PNGs (capture-spec scale), RGB images 8-bit PNGs.
"""

from __future__ import annotations

import datetime as _dt
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml
from numpy.typing import NDArray

from flamectl.calibration.boards import Board, Detection, load_gray, parse_board_spec
from flamectl.calibration.handeye import MODES, HandEyeSample
from flamectl.calibration.pose import board_pose
from flamectl.errors import CalibrationError, FormatError, GeometryError
from flamectl.geometry.camera import PinholeCamera
from flamectl.geometry.transforms import check_transform
from flamectl.io.atomic import JsonlAppender, atomic_write_bytes, atomic_write_text, read_jsonl
from flamectl.io.calibfile import camera_block, parse_camera_block
from flamectl.io.thermal import DEFAULT_SCALE_K, encode_thermal_png
from flamectl.io.yamlfile import read_yaml_mapping

FORMAT = "flamectl-handeye/1"
Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class PoseRecord:
    id: str
    index: int
    image: Path
    T_arm_ee: Array
    q: list[float] | None = None


@dataclass(frozen=True, eq=False)
class HandEyeDataset:
    """A dataset folder's header and recorded poses."""

    root: Path
    camera_name: str
    mode: str
    board_spec: str
    intrinsics: PinholeCamera | None
    planned: int
    seed: int
    records: list[PoseRecord]
    header: dict[str, Any]

    @classmethod
    def open(cls, root: Path | str, warn: Callable[[str], None] | None = None) -> HandEyeDataset:
        root = Path(root)
        hdr_path = root / "dataset.yaml"
        if not hdr_path.is_file():
            msg = f"{root}: not a hand-eye dataset (no dataset.yaml; create one with calibrate collect)"
            raise CalibrationError(msg)
        hdr = read_yaml_mapping(hdr_path, CalibrationError)
        if hdr.get("format") != FORMAT:
            msg = f"{hdr_path}: expected format: {FORMAT}"
            raise CalibrationError(msg)
        mode = str(hdr.get("mode", "eye-in-hand"))
        if mode not in MODES:
            msg = f"{hdr_path}: mode must be one of {', '.join(MODES)}, got {mode!r}"
            raise CalibrationError(msg)
        intr = None
        if hdr.get("intrinsics"):
            intr = parse_camera_block(
                hdr["intrinsics"], f"{hdr_path}: intrinsics", str(hdr.get("camera"))
            )
        records: list[PoseRecord] = []
        poses_path = root / "poses.jsonl"
        seen: set[int] = set()
        if poses_path.is_file():
            for n, rec in enumerate(read_jsonl(poses_path, warn), start=1):
                where = f"{poses_path}:{n}"
                try:
                    T = check_transform(
                        np.asarray(rec["T_arm_ee"], dtype=np.float64), f"{where}: T_arm_ee"
                    )
                    idx = int(rec["index"])
                    image = root / str(rec["image"])
                    rid = str(rec.get("id", f"{idx:06d}"))
                except (KeyError, TypeError, ValueError, GeometryError) as err:
                    msg = f"{where}: bad pose record ({err})"
                    raise CalibrationError(msg) from err
                if idx in seen:
                    continue
                seen.add(idx)
                q = rec.get("q")
                records.append(PoseRecord(rid, idx, image, T, list(q) if q is not None else None))
        return cls(
            root,
            str(hdr.get("camera", "camera")),
            mode,
            str(hdr.get("board", "")),
            intr,
            int(hdr.get("planned", 0)),
            int(hdr.get("seed", 0)),
            records,
            hdr,
        )

    @property
    def done_indices(self) -> set[int]:
        return {r.index for r in self.records if r.image.is_file()}


def create_dataset(
    root: Path,
    *,
    camera_name: str,
    mode: str,
    board: Board,
    intrinsics: PinholeCamera | None,
    planned: int,
    seed: int,
    extra: dict[str, Any] | None = None,
) -> None:
    """Write ``dataset.yaml`` (a new folder, or the same settings as an existing one: resume)."""
    root = Path(root)
    hdr_path = root / "dataset.yaml"
    if hdr_path.is_file():
        old = HandEyeDataset.open(root)
        for key, new in (("camera", camera_name), ("mode", mode), ("board", board.spec())):
            if str(old.header.get(key)) != str(new):
                msg = f"{root}: existing dataset has {key} {old.header.get(key)!r}, not {new!r}; use a new folder"
                raise CalibrationError(msg)
        if old.planned != planned or old.seed != seed:
            msg = (
                f"{root}: existing dataset was planned with {old.planned} poses, seed {old.seed}; "
                f"resume with the same --poses/--seed or use a new folder"
            )
            raise CalibrationError(msg)
        return
    hdr: dict[str, Any] = {
        "format": FORMAT,
        "camera": camera_name,
        "mode": mode,
        "board": board.spec(),
        "intrinsics": camera_block(intrinsics) if intrinsics is not None else None,
        "thermal_scale_K": DEFAULT_SCALE_K,
        "planned": int(planned),
        "seed": int(seed),
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "poses": "poses.jsonl",
    }
    hdr.update(extra or {})
    (root / "images").mkdir(parents=True, exist_ok=True)
    atomic_write_text(hdr_path, yaml.safe_dump(hdr, sort_keys=False, default_flow_style=None))


def append_pose(
    root: Path,
    index: int,
    image: NDArray[Any],
    T_arm_ee: Array,
    q: Array | None = None,
    t: float | None = None,
) -> PoseRecord:
    """Record one pose: the image (Kelvin float → 16-bit radiometric PNG; uint8 → PNG), then its line."""
    root = Path(root)
    rid = f"{index:06d}"
    rel = f"images/{rid}.png"
    if image.dtype == np.uint8:
        ok, buf = cv2.imencode(".png", image)
        if not ok:
            msg = f"could not encode image {rel}"
            raise FormatError(msg)
        data = bytes(buf.tobytes())
    else:
        data = encode_thermal_png(image)
    atomic_write_bytes(root / rel, data)
    rec = {
        "id": rid,
        "index": int(index),
        "image": rel,
        "T_arm_ee": np.asarray(T_arm_ee).tolist(),
        "q": None if q is None else np.asarray(q).tolist(),
        "t": t,
    }
    with JsonlAppender(root / "poses.jsonl") as app:
        app.append(rec)
    return PoseRecord(rid, index, root / rel, np.asarray(T_arm_ee, dtype=np.float64), rec["q"])


def dataset_samples(
    ds: HandEyeDataset, camera: PinholeCamera, board: Board | None = None
) -> tuple[list[HandEyeSample], list[tuple[str, str]]]:
    """Board poses for every recorded image: the samples, and ``(id, reason)`` for skipped ones.

    Missing or unreadable images raise :class:`CalibrationError`; images without a board are skipped.
    """
    board = board or parse_board_spec(ds.board_spec)
    samples: list[HandEyeSample] = []
    skipped: list[tuple[str, str]] = []
    for rec in ds.records:
        img, _ = load_gray(rec.image)
        if (img.shape[1], img.shape[0]) != (camera.width, camera.height):
            msg = (
                f"{rec.image}: image is {img.shape[1]}x{img.shape[0]} but the intrinsics are "
                f"{camera.width}x{camera.height}"
            )
            raise CalibrationError(msg)
        det: Detection | None = board.detect(img)
        if det is None:
            skipped.append((rec.id, "board not found"))
            continue
        T_cam_board, rms = board_pose(camera, det, str(rec.image))
        if rms > 2.0:
            skipped.append((rec.id, f"PnP reprojection {rms:.1f} px (mis-detected board?)"))
            continue
        samples.append(HandEyeSample(rec.id, rec.T_arm_ee, T_cam_board, det))
    return samples, skipped
