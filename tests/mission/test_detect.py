"""Weed detectors on synthetic images: ExG + Otsu + morphology, and a tiny ONNX YOLO-style model."""

from __future__ import annotations

import numpy as np
import pytest

from flamectl.errors import ConfigError
from flamectl.mission.detect import (
    Detection,
    ExgDetector,
    OnnxDetector,
    box_pixels,
    excess_green,
    make_detector,
)


def test_excess_green_values() -> None:
    img = np.array([[[0, 255, 0], [255, 0, 0], [0, 0, 0], [100, 100, 100]]], np.uint8)  # BGR
    exg = excess_green(img)
    np.testing.assert_allclose(exg[0], [2.0, -1.0, 0.0, 0.0], atol=1e-6)


def test_exg_finds_each_plant_with_box_around_it(make_field_image) -> None:
    plants = [(80, 60, 24), (230, 150, 30), (160, 200, 14)]
    img = make_field_image(plants)
    dets = ExgDetector().detect(img)
    assert len(dets) == 3
    for u, v, r in plants:
        match = [d for d in dets if abs(d.center_px[0] - u) < 4 and abs(d.center_px[1] - v) < 4]
        assert len(match) == 1, (u, v, [d.center_px for d in dets])
        d = match[0]
        assert 1.2 * r < d.width_px < 2.4 * r
        assert d.mask is not None and d.mask[v, u]
    # sorted by area, biggest first
    assert dets[0].area_px >= dets[1].area_px >= dets[2].area_px


def test_exg_bare_soil_gives_nothing(make_field_image) -> None:
    assert ExgDetector().detect(make_field_image([])) == []


def test_exg_size_filter_drops_small_and_huge(make_field_image) -> None:
    img = make_field_image([(80, 60, 24), (250, 200, 4)])
    dets = ExgDetector(min_area_px=100).detect(img)
    assert len(dets) == 1 and abs(dets[0].center_px[0] - 80) < 4
    assert ExgDetector(max_area_px=50).detect(img) == []


def test_exg_closing_joins_the_leaves_of_one_plant(make_field_image) -> None:
    img = make_field_image([(160, 120, 40)])
    assert len(ExgDetector(close_px=9).detect(img)) == 1


def test_box_pixels_and_centre_convention() -> None:
    d = Detection((10.0, 20.0, 30.0, 40.0), 1.0)
    assert d.center_px == (19.5, 29.5)
    assert box_pixels(d.bbox, (100, 100)) == (10, 20, 30, 40)
    m = d.bbox_mask((100, 100))
    assert m.sum() == 400 and m[20, 10] and not m[40, 30]
    assert box_pixels((-5.0, -5.0, 500.0, 50.0), (100, 200)) == (0, 0, 200, 50)


def test_detector_rejects_grey_images() -> None:
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        ExgDetector().detect(np.zeros((10, 10), np.uint8))


@pytest.fixture
def tiny_rows(tmp_path, make_tiny_yolo):
    # boxes in the 64×64 network input: a gated one, a duplicate (NMS), a low-score one
    return make_tiny_yolo(
        tmp_path / "tiny.onnx",
        [[32, 24, 16, 8, 0.0], [33, 25, 16, 8, 0.0], [10, 10, 4, 4, 0.01]],
        [True, True, False],
    )


def test_onnx_detector_reads_boxes_and_maps_them_back(tiny_rows) -> None:
    det = OnnxDetector(tiny_rows)  # input size read from the model: 64×64
    assert det.input_size == (64, 64)
    green = np.zeros((128, 256, 3), np.uint8)
    green[..., 1] = 255
    dets = det.detect(green)
    # one box left after NMS; low-score one dropped
    assert len(dets) == 1
    d = dets[0]
    # the letterbox pads half the input with grey 114: mean green = (255 + 114) / 2 / 255
    assert d.score == pytest.approx((255 + 114) / 2 / 255, abs=1e-3)
    # letterbox: scale 0.25, image 256×128 → 64×32 at rows 16..48; box (32,24,16,8) in input px
    x0, y0, x1, y1 = d.bbox
    assert x0 == pytest.approx((32 - 8) / 0.25) and x1 == pytest.approx((32 + 8) / 0.25)
    assert y0 == pytest.approx((24 - 4 - 16) / 0.25) and y1 == pytest.approx((24 + 4 - 16) / 0.25)


def test_onnx_detector_runs_the_graph_on_the_image(tiny_rows) -> None:
    det = OnnxDetector(tiny_rows, conf_threshold=0.5)
    grey = np.full((64, 64, 3), 60, np.uint8)  # mean green 60/255 < 0.5: nothing
    assert det.detect(grey) == []
    raw = det.raw_output(grey)
    assert raw.shape == (1, 16, 6)
    assert raw[0, 0, 4] == pytest.approx(60 / 255, abs=1e-3)


def test_onnx_channels_first_layout(tmp_path, make_tiny_yolo) -> None:
    path = make_tiny_yolo(
        tmp_path / "v8.onnx",
        [[20, 40, 10, 10, 0.9], [50, 10, 6, 6, 0.1]],
        [False, False],
        "channels",
    )
    dets = OnnxDetector(path).detect(np.zeros((64, 64, 3), np.uint8))
    assert len(dets) == 1
    assert dets[0].bbox == pytest.approx((15.0, 35.0, 25.0, 45.0))
    assert dets[0].score == pytest.approx(0.9)


def test_onnx_class_filter_and_missing_file(tiny_rows, tmp_path) -> None:
    green = np.zeros((64, 64, 3), np.uint8)
    green[..., 1] = 255
    assert OnnxDetector(tiny_rows, class_ids=[1]).detect(green) == []
    with pytest.raises(ConfigError, match="not found"):
        OnnxDetector(tmp_path / "nope.onnx")


def test_make_detector_from_mission_config(tiny_rows) -> None:
    from flamectl.config.schema import MissionConfig

    assert make_detector(MissionConfig()).name == "exg"
    cfg = MissionConfig(detector="onnx", onnx_model=tiny_rows)
    assert isinstance(make_detector(cfg), OnnxDetector)
