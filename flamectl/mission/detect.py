"""Weed detection in a colour image: a pluggable :class:`Detector`.

Two detectors ship:

- :class:`ExgDetector` — the classical vegetation detector, no weights: the excess-green index
  ``ExG = 2g − r − b`` of the chromatic coordinates (r, g, b = R, G, B / (R + G + B)), an Otsu
  threshold (floored at ``min_exg`` so a bare-soil image yields nothing), a morphological opening
  (speckle) and closing (joins the leaves of one plant), connected components, size filters.
- :class:`OnnxDetector` — a YOLO-style box detector exported to ONNX (the paper used YOLOv6), run
  through OpenCV's DNN module. Both output layouts are read: rows ``(1, N, 5 + C)`` =
  ``cx, cy, w, h, objectness, class scores...`` (YOLOv5/v6) and channels-first ``(1, 4 + C, N)``
  without objectness (YOLOv8). Boxes are in the letterboxed network input's pixels; they are mapped
  back to the image and de-duplicated by non-maximum suppression.

Boxes are ``(x0, y0, x1, y1)`` in pixel-edge coordinates: the box covers the pixels with column
``x0 <= u < x1`` and row ``y0 <= v < y1`` (for integer boxes). The box centre in OpenCV pixel
coordinates (origin at the centre of the top-left pixel) is ``((x0 + x1) / 2 - 0.5, (y0 + y1) / 2 - 0.5)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np
from numpy.typing import NDArray

from flamectl.errors import ConfigError

Mask = NDArray[np.bool_]


@dataclass(frozen=True, eq=False)
class Detection:
    """One detected plant.

    Attributes
    ----------
    bbox : tuple of 4 floats
        ``(x0, y0, x1, y1)`` pixel-edge coordinates (see the module docstring).
    score : float
        Detector confidence in [0, 1] (ExG: the component's mean excess green, clipped).
    label : str
    mask : ndarray (height, width) bool or None
        The plant's pixels (classical detector); None for box detectors.
    """

    bbox: tuple[float, float, float, float]
    score: float
    label: str = "weed"
    mask: Mask | None = field(default=None, repr=False)

    @property
    def center_px(self) -> tuple[float, float]:
        """Box centre (u, v) in OpenCV pixel coordinates."""
        x0, y0, x1, y1 = self.bbox
        return ((x0 + x1) / 2 - 0.5, (y0 + y1) / 2 - 0.5)

    @property
    def width_px(self) -> float:
        return self.bbox[2] - self.bbox[0]

    @property
    def height_px(self) -> float:
        return self.bbox[3] - self.bbox[1]

    @property
    def area_px(self) -> float:
        """Mask area if known, else the box area."""
        if self.mask is not None:
            return float(np.count_nonzero(self.mask))
        return self.width_px * self.height_px

    def bbox_mask(self, shape: tuple[int, int]) -> Mask:
        """Boolean image (shape = (height, width)) of the pixels inside the box."""
        out = np.zeros(shape, dtype=bool)
        x0, y0, x1, y1 = box_pixels(self.bbox, shape)
        out[y0:y1, x0:x1] = True
        return out

    def pixel_mask(self, shape: tuple[int, int]) -> Mask:
        """The plant's pixels: the mask if known, else the box."""
        return self.mask if self.mask is not None else self.bbox_mask(shape)

    def to_record(self) -> dict[str, object]:
        return {
            "bbox": [round(float(v), 2) for v in self.bbox],
            "score": round(float(self.score), 4),
            "label": self.label,
            "center_px": [round(v, 2) for v in self.center_px],
        }


def box_pixels(bbox: Sequence[float], shape: tuple[int, int]) -> tuple[int, int, int, int]:
    """Integer pixel ranges ``(x0, y0, x1, y1)`` of a box, clipped to an image of ``shape``.

    A pixel belongs to a float box when its centre lies inside it.
    """
    h, w = shape
    x0 = int(np.clip(np.ceil(bbox[0] - 0.5), 0, w))
    y0 = int(np.clip(np.ceil(bbox[1] - 0.5), 0, h))
    x1 = int(np.clip(np.ceil(bbox[2] - 0.5), 0, w))
    y1 = int(np.clip(np.ceil(bbox[3] - 0.5), 0, h))
    return x0, y0, max(x0, x1), max(y0, y1)


class Detector(Protocol):
    """Finds plants in a BGR image; detections sorted by decreasing score × area."""

    name: str

    def detect(self, color_bgr: NDArray[np.uint8]) -> list[Detection]: ...


def _check_image(color_bgr: NDArray[np.uint8]) -> NDArray[np.uint8]:
    img = np.asarray(color_bgr)
    if img.ndim != 3 or img.shape[2] != 3:
        msg = f"detector: expected a colour image of shape (H, W, 3), got {img.shape}"
        raise ValueError(msg)
    return img.astype(np.uint8, copy=False)


def excess_green(color_bgr: NDArray[np.uint8]) -> NDArray[np.float32]:
    """ExG = 2g − r − b of the chromatic coordinates, shape (H, W), in [−1, 2] (0 for black)."""
    img = _check_image(color_bgr).astype(np.float32)
    s = img.sum(axis=2)
    s[s == 0] = 1.0
    b, g, r = img[..., 0] / s, img[..., 1] / s, img[..., 2] / s
    return np.asarray(2 * g - r - b, dtype=np.float32)


def _kernel(px: int) -> NDArray[np.uint8] | None:
    if px <= 1:
        return None
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (px, px))


@dataclass(frozen=True)
class ExgDetector:
    """Excess green + Otsu + morphology + connected components.

    Attributes
    ----------
    min_exg : float
        Floor of the threshold: pixels with ExG below it are never vegetation (bare soil has
        ExG ≈ 0, green leaves 0.3–0.8), so an image without plants gives no detection.
    open_px, close_px : int
        Diameters of the opening (removes speckle) and closing (joins leaves) kernels.
    min_area_px, max_area_px : int
        Components outside this area range are dropped (noise; the whole canopy).
    """

    min_exg: float = 0.12
    open_px: int = 3
    close_px: int = 9
    min_area_px: int = 30
    max_area_px: int = 10**9
    name: str = "exg"

    def vegetation_mask(self, color_bgr: NDArray[np.uint8]) -> Mask:
        """Pixels classified as vegetation (after morphology), shape (H, W)."""
        exg = excess_green(color_bgr)
        scaled = np.clip((exg + 1.0) / 3.0 * 255.0, 0, 255).astype(np.uint8)
        otsu, _ = cv2.threshold(scaled, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
        thr = max(float(otsu) / 255.0 * 3.0 - 1.0, self.min_exg)
        mask = (exg > thr).astype(np.uint8)
        k = _kernel(self.open_px)
        if k is not None:
            mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, k)
        k = _kernel(self.close_px)
        if k is not None:
            mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, k)
        return mask.astype(bool)

    def detect(self, color_bgr: NDArray[np.uint8]) -> list[Detection]:
        exg = excess_green(color_bgr)
        veg = self.vegetation_mask(color_bgr)
        n, labels, stats, _ = cv2.connectedComponentsWithStats(veg.astype(np.uint8), connectivity=8)
        out: list[Detection] = []
        for i in range(1, n):
            area = int(stats[i, cv2.CC_STAT_AREA])
            if not self.min_area_px <= area <= self.max_area_px:
                continue
            x, y = int(stats[i, cv2.CC_STAT_LEFT]), int(stats[i, cv2.CC_STAT_TOP])
            w, h = int(stats[i, cv2.CC_STAT_WIDTH]), int(stats[i, cv2.CC_STAT_HEIGHT])
            m = labels == i
            score = float(np.clip(np.mean(exg[m]), 0.0, 1.0))
            out.append(
                Detection((float(x), float(y), float(x + w), float(y + h)), score, "weed", m)
            )
        out.sort(key=lambda d: d.area_px, reverse=True)
        return out


@dataclass
class OnnxDetector:
    """A YOLO-style ONNX detector through ``cv2.dnn``.

    Attributes
    ----------
    model_path : Path
    input_size : (width, height) or None
        Network input size; None reads it from the model's input shape (must then be static).
    conf_threshold, nms_threshold : float
    class_ids : sequence of int or None
        Classes that count as weeds (None: all).
    layout : "auto" | "rows" | "channels"
        ``rows``: (1, N, 5 + C) with objectness; ``channels``: (1, 4 + C, N) without; ``auto``
        picks ``channels`` when the middle axis is the shorter one.
    """

    model_path: Path
    input_size: tuple[int, int] | None = None
    conf_threshold: float = 0.25
    nms_threshold: float = 0.45
    class_ids: Sequence[int] | None = None
    layout: str = "auto"
    name: str = "onnx"

    def __post_init__(self) -> None:
        path = Path(self.model_path)
        if not path.is_file():
            msg = f"ONNX detector: model file not found: {path}"
            raise ConfigError(msg)
        try:
            self._net = cv2.dnn.readNetFromONNX(str(path))
        except cv2.error as err:
            msg = f"ONNX detector: OpenCV cannot load {path}: {str(err).strip().splitlines()[-1]}"
            raise ConfigError(msg) from err
        if self.input_size is None:
            self.input_size = _static_input_size(path)
        if self.layout not in ("auto", "rows", "channels"):
            msg = f"ONNX detector: layout must be auto, rows or channels, got {self.layout!r}"
            raise ConfigError(msg)

    def _letterbox(self, img: NDArray[np.uint8]) -> tuple[NDArray[np.uint8], float, float, float]:
        assert self.input_size is not None
        iw, ih = self.input_size
        h, w = img.shape[:2]
        scale = min(iw / w, ih / h)
        nw, nh = round(w * scale), round(h * scale)
        resized = cv2.resize(img, (nw, nh), interpolation=cv2.INTER_LINEAR)
        px, py = (iw - nw) / 2, (ih - nh) / 2
        top, left = int(np.floor(py)), int(np.floor(px))
        canvas = cv2.copyMakeBorder(
            resized,
            top,
            ih - nh - top,
            left,
            iw - nw - left,
            cv2.BORDER_CONSTANT,
            value=(114, 114, 114),
        )
        return canvas, scale, float(left), float(top)

    def raw_output(self, color_bgr: NDArray[np.uint8]) -> NDArray[np.float32]:
        """The network's output for an image (letterboxed, RGB, 0–1, NCHW)."""
        canvas, _, _, _ = self._letterbox(_check_image(color_bgr))
        blob = cv2.dnn.blobFromImage(canvas, 1.0 / 255.0, swapRB=True, crop=False)
        self._net.setInput(blob)
        return np.asarray(self._net.forward(), dtype=np.float32)

    def detect(self, color_bgr: NDArray[np.uint8]) -> list[Detection]:
        img = _check_image(color_bgr)
        _, scale, left, top = self._letterbox(img)
        out = self.raw_output(img)
        rows = _rows(out, self.layout)
        has_obj = _has_objectness(out, self.layout)
        boxes_xywh: list[list[float]] = []
        scores: list[float] = []
        classes: list[int] = []
        for row in rows:
            if has_obj:
                obj, cls_scores = float(row[4]), row[5:]
            else:
                obj, cls_scores = 1.0, row[4:]
            if cls_scores.size:
                c = int(np.argmax(cls_scores))
                conf = obj * float(cls_scores[c])
            else:
                c, conf = 0, obj
            if conf < self.conf_threshold:
                continue
            if self.class_ids is not None and c not in self.class_ids:
                continue
            cx, cy, bw, bh = (float(v) for v in row[:4])
            boxes_xywh.append(
                [(cx - bw / 2 - left) / scale, (cy - bh / 2 - top) / scale, bw / scale, bh / scale]
            )
            scores.append(conf)
            classes.append(c)
        if not boxes_xywh:
            return []
        keep = cv2.dnn.NMSBoxes(boxes_xywh, scores, self.conf_threshold, self.nms_threshold)
        h, w = img.shape[:2]
        dets = []
        for i in np.asarray(keep, dtype=int).reshape(-1):
            x, y, bw, bh = boxes_xywh[i]
            x0, y0 = float(np.clip(x, 0, w)), float(np.clip(y, 0, h))
            x1, y1 = float(np.clip(x + bw, 0, w)), float(np.clip(y + bh, 0, h))
            if x1 - x0 < 1 or y1 - y0 < 1:
                continue
            dets.append(Detection((x0, y0, x1, y1), scores[i], f"class{classes[i]}"))
        dets.sort(key=lambda d: d.score, reverse=True)
        return dets


def _rows(out: NDArray[np.float32], layout: str) -> NDArray[np.float32]:
    a = np.asarray(out, dtype=np.float32)
    if a.ndim == 3:
        a = a[0]
    if a.ndim != 2:
        msg = f"ONNX detector: expected an output of shape (1, N, K) or (1, K, N), got {out.shape}"
        raise ConfigError(msg)
    channels = layout == "channels" or (layout == "auto" and a.shape[0] < a.shape[1])
    return a.T if channels else a


def _has_objectness(out: NDArray[np.float32], layout: str) -> bool:
    a = out[0] if out.ndim == 3 else out
    return not (layout == "channels" or (layout == "auto" and a.shape[0] < a.shape[1]))


def _static_input_size(path: Path) -> tuple[int, int]:
    """(width, height) of the model's first input, read from the ONNX graph."""
    try:
        import onnx
    except ImportError as err:  # pragma: no cover - onnx is a dev dependency
        msg = "ONNX detector: set mission.onnx_input_size (the onnx package is not installed to read it)"
        raise ConfigError(msg) from err
    model = onnx.load(str(path), load_external_data=False)
    dims = model.graph.input[0].type.tensor_type.shape.dim
    vals = [d.dim_value for d in dims]
    if len(vals) != 4 or vals[2] <= 0 or vals[3] <= 0:
        msg = f"ONNX detector: {path} has a dynamic input shape; set mission.onnx_input_size"
        raise ConfigError(msg)
    return int(vals[3]), int(vals[2])


def make_detector(mission: object) -> Detector:
    """The detector a :class:`flamectl.config.schema.MissionConfig` asks for."""
    kind = getattr(mission, "detector", "exg")
    if kind == "onnx":
        model = getattr(mission, "onnx_model", None)
        if model is None:
            msg = "mission.detector is 'onnx' but mission.onnx_model is not set"
            raise ConfigError(msg)
        size = getattr(mission, "onnx_input_size", None)
        classes = getattr(mission, "onnx_class_ids", None)
        return OnnxDetector(
            Path(model),
            tuple(size) if size else None,  # type: ignore[arg-type]
            conf_threshold=float(getattr(mission, "onnx_conf_threshold", 0.25)),
            class_ids=list(classes) if classes is not None else None,
        )
    return ExgDetector(
        min_exg=float(getattr(mission, "exg_min", 0.12)),
        min_area_px=int(getattr(mission, "min_weed_area_px", 30)),
    )
