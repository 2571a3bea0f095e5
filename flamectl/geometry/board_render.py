"""Images of planar calibration boards seen by a camera: printed (8-bit grey) and heated (Kelvin).

Pure geometry (a board pattern, a camera, a pose → an image), so that both the simulator
(:mod:`flamectl.hardware.sim.render`) and the calibration tests can use it without the hardware
layer importing calibration. A board is anything shaped like :class:`BoardPattern`
(:class:`flamectl.calibration.boards.Board` is). Each output pixel's ray (through OpenCV's
distortion, :attr:`PinholeCamera.pixel_rays`) is cut with the board plane and looked up in a texture
of the board, at ``supersample``× resolution and area-averaged down, so corners land where
:meth:`PinholeCamera.project` puts them.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any, Protocol

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from flamectl.geometry.camera import PinholeCamera
from flamectl.geometry.transforms import invert

Array = NDArray[np.float64]


class BoardPattern(Protocol):
    """What the renderer reads of a board (:class:`flamectl.calibration.boards.Board` has it)."""

    @property
    def kind(self) -> str:
        """``chessboard``, ``circles`` or ``charuco``."""

    @property
    def cols(self) -> int: ...

    @property
    def rows(self) -> int: ...

    @property
    def size_m(self) -> float:
        """Square side (chessboard, charuco) or grid unit (circles), metres."""

    @property
    def extent_m(self) -> tuple[float, float]:
        """Width and height of the pattern's point set, metres."""

    @property
    def object_points(self) -> Array:
        """Board points in the board frame, shape (N, 3), metres."""

    def charuco(self) -> Any:
        """The OpenCV ``aruco.CharucoBoard`` (charuco boards only)."""


_PX_PER_UNIT = 48  # texture pixels per square (chessboard, charuco) or grid unit (circles)


def board_texture(board: BoardPattern) -> tuple[NDArray[np.float32], float, tuple[float, float]]:
    """The board's pattern: reflectance image (1 = paper, 0 = ink), pixels per metre, and the board-frame
    (x, y) of the texture's pixel (0, 0) centre."""
    s = board.size_m
    ppm = _PX_PER_UNIT / s
    if board.kind == "chessboard":
        # squares from -s .. cols*s (x) and -s .. rows*s (y), plus one square of white margin
        x0, y0 = -2 * s, -2 * s
        nx, ny = board.cols + 3, board.rows + 3
        tex = np.ones((ny * _PX_PER_UNIT, nx * _PX_PER_UNIT), np.float32)
        for b in range(board.rows + 1):
            for a in range(board.cols + 1):
                if (a + b) % 2 == 0:  # the cell between corners 0, 1, cols, cols+1 is dark
                    r0, c0 = (b + 1) * _PX_PER_UNIT, (a + 1) * _PX_PER_UNIT
                    tex[r0 : r0 + _PX_PER_UNIT, c0 : c0 + _PX_PER_UNIT] = 0.0
    elif board.kind == "circles":
        w, h = board.extent_m
        x0, y0 = -2 * s, -2 * s
        W, H = round((w + 4 * s) * ppm), round((h + 4 * s) * ppm)
        img = np.full((H, W), 255, np.uint8)
        shift = 4
        for X, Y, _ in board.object_points:
            c = (round(((X - x0) * ppm) * (1 << shift)), round(((Y - y0) * ppm) * (1 << shift)))
            cv2.circle(img, c, round(0.45 * _PX_PER_UNIT * (1 << shift)), 0, -1, cv2.LINE_AA, shift)
        tex = img.astype(np.float32) / 255.0
    else:
        margin = _PX_PER_UNIT
        size = (board.cols * _PX_PER_UNIT + 2 * margin, board.rows * _PX_PER_UNIT + 2 * margin)
        img = board.charuco().generateImage(size, marginSize=margin, borderBits=1)
        tex = img.astype(np.float32) / 255.0
        x0, y0 = -margin / ppm, -margin / ppm
    # pixel centre convention: texture pixel k covers [x0 + k/ppm, x0 + (k+1)/ppm)
    return tex, ppm, (x0 + 0.5 / ppm, y0 + 0.5 / ppm)


@lru_cache(maxsize=8)
def _rays(K: bytes, dist: bytes, width: int, height: int, supersample: int) -> Array:
    cam = PinholeCamera(np.frombuffer(K).reshape(3, 3), np.frombuffer(dist), width, height).scaled(
        supersample
    )
    return np.asarray(cam.pixel_rays.reshape(-1, 3))


def render_reflectance(
    board: BoardPattern,
    camera: PinholeCamera,
    T_cam_board: ArrayLike,
    *,
    supersample: int = 0,
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Board reflectance seen by ``camera`` at pose ``T_cam_board`` (1 = paper, 0 = ink, 1 off the
    board) and the fraction of each pixel the board covers; both shape (height, width).

    ``supersample`` defaults to 3 for images up to 320 px wide and 1 above (bilinear texture
    lookup is smooth enough there).
    """
    ss = supersample or (3 if camera.width <= 320 else 1)
    tex, ppm, (tx0, ty0) = board_texture(board)
    rays = _rays(camera.K.tobytes(), camera.dist.tobytes(), camera.width, camera.height, ss)
    H, W = camera.height * ss, camera.width * ss
    T_board_cam = invert(np.asarray(T_cam_board, dtype=np.float64))
    d = rays @ T_board_cam[:3, :3].T
    o = T_board_cam[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -o[2] / d[:, 2]
    hit = np.isfinite(t) & (t > 0)
    x = np.where(hit, o[0] + t * d[:, 0], -1e9)
    y = np.where(hit, o[1] + t * d[:, 1], -1e9)
    map_x = ((x - tx0) * ppm).reshape(H, W).astype(np.float32)
    map_y = ((y - ty0) * ppm).reshape(H, W).astype(np.float32)
    refl = cv2.remap(
        tex, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=1.0
    )
    ones = np.ones_like(tex)
    cover = cv2.remap(
        ones, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0.0
    )
    if ss > 1:
        refl = cv2.resize(refl, (camera.width, camera.height), interpolation=cv2.INTER_AREA)
        cover = cv2.resize(cover, (camera.width, camera.height), interpolation=cv2.INTER_AREA)
    return np.asarray(refl, dtype=np.float32), np.asarray(cover, dtype=np.float32)


def render_gray(
    board: BoardPattern,
    camera: PinholeCamera,
    T_cam_board: ArrayLike,
    *,
    noise: float = 2.0,
    rng: np.random.Generator | None = None,
) -> NDArray[np.uint8]:
    """A printed board in an 8-bit grey image (ink ≈ 30, paper ≈ 220, Gaussian noise ``noise``)."""
    refl, cover = render_reflectance(board, camera, T_cam_board)
    img = 120.0 + cover * (30.0 + 190.0 * refl - 120.0)
    if noise > 0:
        img = img + (rng or np.random.default_rng()).normal(0.0, noise, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def render_heated(
    board: BoardPattern,
    camera: PinholeCamera,
    T_cam_board: ArrayLike,
    *,
    ambient_K: float = 293.15,
    hot_K: float = 318.15,
    blur_px: float = 0.6,
    noise_K: float = 0.05,
    rng: np.random.Generator | None = None,
) -> NDArray[np.float32]:
    """A heated board in a thermal image, Kelvin: the ink (high emissivity) reads ``hot_K``, the bare
    board a little above ambient, the scene ``ambient_K``; optics blur ``blur_px`` and noise ``noise_K``."""
    refl, cover = render_reflectance(board, camera, T_cam_board)
    board_bg_K = ambient_K + 0.2 * (hot_K - ambient_K)
    temp: NDArray[Any] = ambient_K + cover * (hot_K + (board_bg_K - hot_K) * refl - ambient_K)
    if blur_px > 0:
        temp = cv2.GaussianBlur(temp.astype(np.float32), (0, 0), blur_px)
    if noise_K > 0:
        temp = temp + (rng or np.random.default_rng()).normal(0.0, noise_K, temp.shape)
    return np.asarray(temp, dtype=np.float32)
