"""Fixtures of the mission tests: synthetic field images and a tiny ONNX detector."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest


def field_image(
    plants: list[tuple[int, int, int]], shape: tuple[int, int] = (240, 320), seed: int = 0
) -> np.ndarray:
    """A BGR image of textured brown soil with green plants: (u, v, radius_px) each, leafy."""
    rng = np.random.default_rng(seed)
    h, w = shape
    img = np.empty((h, w, 3), np.float32)
    img[...] = (60, 90, 125)  # soil, BGR
    img += rng.normal(0, 12, (h, w, 1))  # brightness texture
    img += rng.normal(0, 4, (h, w, 3))
    for u, v, r in plants:
        for k in range(5):  # five leaves around the centre
            a = 2 * np.pi * k / 5 + 0.3
            cu, cv_ = int(u + 0.5 * r * np.cos(a)), int(v + 0.5 * r * np.sin(a))
            cv2.ellipse(
                img,
                (cu, cv_),
                (max(r // 2, 2), max(r // 3, 1)),
                np.degrees(a),
                0,
                360,
                (45, 150, 60),
                -1,
            )
        cv2.circle(img, (u, v), max(r // 4, 1), (40, 140, 55), -1)
    return np.clip(img, 0, 255).astype(np.uint8)


def build_tiny_yolo(
    path: Path, boxes: list[list[float]], gated: list[bool], layout: str = "rows"
) -> Path:
    """A tiny ONNX 'detector' built with onnx.helper (no download). Input 1×3×64×64.

    Each row is a fixed box ``[cx, cy, w, h, score]`` (network input pixels); for ``gated`` rows
    the score is instead the image's mean green channel (so the graph really reads the image).
    ``rows``: output (1, N, 6) = cx, cy, w, h, objectness, class score (YOLOv5/v6);
    ``channels``: output (1, 5, N) = cx, cy, w, h, class score (YOLOv8).
    """
    onnx = pytest.importorskip("onnx")
    from onnx import TensorProto, helper, numpy_helper

    # pad to 16 candidate rows (all-zero: score 0), so N > K as in real models (auto layout)
    boxes = list(boxes) + [[0.0, 0.0, 0.0, 0.0, 0.0]] * max(0, 16 - len(boxes))
    gated = list(gated) + [False] * max(0, 16 - len(gated))
    n = len(boxes)
    k = 6 if layout == "rows" else 5
    score_col = 4
    C = np.zeros((1, n, k), np.float32)
    M = np.zeros((1, n, k), np.float32)
    for i, (b, g) in enumerate(zip(boxes, gated, strict=True)):
        C[0, i, :4] = b[:4]
        if layout == "rows":
            C[0, i, 5] = 1.0  # one class with score 1; objectness carries the confidence
        if g:
            M[0, i, score_col] = 1.0
        else:
            C[0, i, score_col] = b[4]
    last = "output" if layout == "rows" else "rows"
    nodes = [
        helper.make_node("Slice", ["images", "st", "en", "ax"], ["g"]),
        helper.make_node("ReduceMean", ["g"], ["gm"], keepdims=1),
        helper.make_node("Reshape", ["gm", "shp"], ["g3"]),
        helper.make_node("Mul", ["M", "g3"], ["mg"]),
        helper.make_node("Add", ["C", "mg"], [last]),
    ]
    if layout != "rows":
        nodes.append(helper.make_node("Transpose", ["rows"], ["output"], perm=[0, 2, 1]))
    out_shape = [1, n, k] if layout == "rows" else [1, k, n]
    inits = [
        numpy_helper.from_array(np.array([1], np.int64), "st"),
        numpy_helper.from_array(np.array([2], np.int64), "en"),
        numpy_helper.from_array(np.array([1], np.int64), "ax"),
        numpy_helper.from_array(np.array([1, 1, 1], np.int64), "shp"),
        numpy_helper.from_array(C, "C"),
        numpy_helper.from_array(M, "M"),
    ]
    graph = helper.make_graph(
        nodes,
        "tiny_yolo",
        [helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, 64, 64])],
        [helper.make_tensor_value_info("output", TensorProto.FLOAT, out_shape)],
        inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return path


@pytest.fixture
def make_field_image():
    """``make_field_image(plants, shape=(240, 320), seed=0)`` → BGR image (see :func:`field_image`)."""
    return field_image


@pytest.fixture
def make_tiny_yolo():
    """``make_tiny_yolo(path, boxes, gated, layout)`` → path of a tiny ONNX model."""
    return build_tiny_yolo
