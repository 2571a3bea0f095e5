"""Calibration targets: chessboards, asymmetric circle grids and ChArUco boards, and their detection.

A board is given by a spec string or a board file (``calib/boards/*.yaml``):

- ``chessboard:COLSxROWS:SQUARE`` — COLS×ROWS *inner corners*, square side in metres
  (``chessboard:9x6:0.025``);
- ``circles:COLSxROWS:SPACING`` — OpenCV's asymmetric circle grid, COLS circles per row, ROWS rows;
  circle ``(i, j)`` (row i, column j) sits at ``((2j + i mod 2)·s, i·s)``, so neighbours in one row are
  ``2s`` apart (``circles:4x11:0.02``) — the usual heated target for thermal cameras;
- ``charuco:COLSxROWS:SQUARE:MARKER[:DICT]`` — COLS×ROWS *squares*, square and marker side in metres,
  an ArUco dictionary name (default ``DICT_4X4_50``).

The board frame is OpenCV's object-point frame: origin at the first corner / circle, x along a row,
y along a column, z into the board (the side facing away from the camera), metres. A board file may
also give ``T_board_nozzle`` (the nozzle frame {H} in the board frame) for a board mounted on the
nozzle head.

Detection is OpenCV's (``findChessboardCorners`` + ``cornerSubPix``, ``findChessboardCornersSB``,
``findCirclesGrid``, ``aruco.CharucoDetector``). Thermal images are shown to the detectors with hot
as dark ("hot = dark ink"), so a heated pattern looks like a printed one.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from importlib.resources import files
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml
from numpy.typing import NDArray

from flamectl.errors import CalibrationError, GeometryError
from flamectl.geometry.transforms import check_transform
from flamectl.io.yamlfile import load_yaml_file

Array = NDArray[np.float64]

KINDS = ("chessboard", "circles", "charuco")
DETECTORS = ("auto", "classic", "sb")
# The board files shipped in the package (``flamectl/data/calib`` links to the repository's
# ``calib/``); ``calib/boards`` of the current directory is looked at first, for a user's own boards.
DEFAULT_BOARDS_DIR = Path(str(files("flamectl").joinpath("data", "calib", "boards")))
LOCAL_BOARDS_DIR = Path("calib/boards")
_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.001)


@dataclass(frozen=True, eq=False)
class Board:
    """A planar calibration target.

    Attributes
    ----------
    kind : str
        ``chessboard``, ``circles`` or ``charuco``.
    cols, rows : int
        Inner corners (chessboard), circles per row and rows (circles), squares (charuco).
    size_m : float
        Square side (chessboard, charuco) or grid unit ``s`` (circles), metres.
    marker_m : float
        ArUco marker side (charuco only), metres.
    dictionary : str
        ArUco dictionary name (charuco only).
    T_board_nozzle : ndarray, shape (4, 4), or None
        Pose of the nozzle frame {H} in the board frame, for a board mounted on the nozzle.
    detector : str
        Chessboard detector: ``auto`` (classic + sub-pixel, falling back to the SB detector), ``classic``
        or ``sb``.
    name : str
        The spec string or board file it came from.
    """

    kind: str
    cols: int
    rows: int
    size_m: float
    marker_m: float = 0.0
    dictionary: str = "DICT_4X4_50"
    T_board_nozzle: Array | None = None
    detector: str = "auto"
    name: str = ""
    _cache: dict[str, Any] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        where = self.name or "board"
        if self.kind not in KINDS:
            msg = f"{where}: unknown board kind {self.kind!r} (expected one of {', '.join(KINDS)})"
            raise CalibrationError(msg)
        min_n = 3 if self.kind == "charuco" else 2
        if self.cols < min_n or self.rows < min_n:
            msg = f"{where}: need at least {min_n}x{min_n}, got {self.cols}x{self.rows}"
            raise CalibrationError(msg)
        if not (np.isfinite(self.size_m) and self.size_m > 0):
            msg = f"{where}: square size must be a positive number of metres, got {self.size_m}"
            raise CalibrationError(msg)
        if self.kind == "charuco":
            if not (0 < self.marker_m < self.size_m):
                msg = f"{where}: marker size must be positive and smaller than the square ({self.marker_m} m)"
                raise CalibrationError(msg)
            if not hasattr(cv2.aruco, self.dictionary):
                msg = f"{where}: unknown ArUco dictionary {self.dictionary!r} (e.g. DICT_4X4_50)"
                raise CalibrationError(msg)
        if self.detector not in DETECTORS:
            msg = f"{where}: detector must be one of {', '.join(DETECTORS)}, got {self.detector!r}"
            raise CalibrationError(msg)

    # ------------------------------------------------------------------ geometry
    @property
    def n_points(self) -> int:
        if self.kind == "charuco":
            return (self.cols - 1) * (self.rows - 1)
        return self.cols * self.rows

    @property
    def object_points(self) -> Array:
        """All board points in the board frame, shape (n_points, 3), metres, in detector order."""
        if "obj" not in self._cache:
            if self.kind == "chessboard":
                g = np.mgrid[0 : self.cols, 0 : self.rows].T.reshape(-1, 2) * self.size_m
            elif self.kind == "circles":
                g = np.array(
                    [
                        ((2 * j + i % 2) * self.size_m, i * self.size_m)
                        for i in range(self.rows)
                        for j in range(self.cols)
                    ]
                )
            else:
                g = np.asarray(self.charuco().getChessboardCorners(), dtype=np.float64)[:, :2]
            obj = np.zeros((g.shape[0], 3))
            obj[:, :2] = g
            self._cache["obj"] = obj
        return np.asarray(self._cache["obj"])

    @property
    def extent_m(self) -> tuple[float, float]:
        """Width and height (metres) of the pattern's point set."""
        p = self.object_points
        return float(np.ptp(p[:, 0])), float(np.ptp(p[:, 1]))

    @property
    def orientation_unique(self) -> bool:
        """Whether a detection's point order is unique (no 180° ambiguity) — needed for extrinsics."""
        if self.kind == "chessboard":
            return (self.cols % 2) != (self.rows % 2)
        return True

    def charuco(self) -> Any:
        """The OpenCV ``aruco.CharucoBoard`` (charuco boards only)."""
        if "charuco" not in self._cache:
            d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
            self._cache["charuco"] = cv2.aruco.CharucoBoard(
                (self.cols, self.rows), self.size_m, self.marker_m, d
            )
        return self._cache["charuco"]

    def spec(self) -> str:
        """The inline spec string of this board."""
        base = f"{self.kind}:{self.cols}x{self.rows}:{self.size_m:g}"
        if self.kind == "charuco":
            base += f":{self.marker_m:g}:{self.dictionary}"
        return base

    # ------------------------------------------------------------------ detection
    def detect(self, image: NDArray[np.uint8], subpix_win: int | None = None) -> Detection | None:
        """Find the board in an 8-bit grey image; None if it is not (fully, for grids) visible.

        ``subpix_win`` is cornerSubPix's half window (pixels); by default it scales with the image
        (11 at 512 px, 3 at 120 px).
        """
        if image.ndim != 2 or image.dtype != np.uint8:
            msg = f"board detection needs an 8-bit grey image, got {image.dtype} {image.shape}"
            raise CalibrationError(msg)
        if self.kind == "chessboard":
            return self._detect_chessboard(image, subpix_win)
        if self.kind == "circles":
            return self._detect_circles(image)
        return self._detect_charuco(image)

    def _detect_chessboard(
        self, img: NDArray[np.uint8], subpix_win: int | None
    ) -> Detection | None:
        size = (self.cols, self.rows)
        win = subpix_win or int(np.clip(round(min(img.shape) / 46), 2, 11))
        corners = None
        method = ""
        if self.detector in ("auto", "classic"):
            flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
            ok, c = cv2.findChessboardCorners(img, size, None, flags)
            if ok:
                corners = cv2.cornerSubPix(img, c, (win, win), (-1, -1), _SUBPIX_CRITERIA)
                method = "findChessboardCorners+cornerSubPix"
        if corners is None and self.detector in ("auto", "sb"):
            # The SB detector is markedly better on low-resolution (thermal) images; upsample tiny ones.
            scale = 2 if max(img.shape) < 400 else 1
            work = (
                cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_CUBIC)
                if scale > 1
                else img
            )
            ok, c = cv2.findChessboardCornersSB(
                work, size, None, cv2.CALIB_CB_ACCURACY | cv2.CALIB_CB_NORMALIZE_IMAGE
            )
            if ok:
                corners = (c.reshape(-1, 2) + 0.5) / scale - 0.5
                method = "findChessboardCornersSB"
        if corners is None:
            return None
        px = np.asarray(corners, dtype=np.float64).reshape(-1, 2)
        if self.orientation_unique and not self._first_cell_dark(img, px):
            px = px[::-1].copy()
        return Detection(px, self.object_points.copy(), method)

    def _first_cell_dark(self, img: NDArray[np.uint8], px: Array) -> bool:
        """Whether the cell between corners 0, 1, cols, cols+1 is darker than its neighbour cell."""
        g = px.reshape(self.rows, self.cols, 2)

        def cell_mean(i: int, j: int) -> float:
            quad = np.array([g[i, j], g[i, j + 1], g[i + 1, j + 1], g[i + 1, j]], dtype=np.float32)
            shrink = quad.mean(axis=0) + 0.5 * (quad - quad.mean(axis=0))
            mask = np.zeros(img.shape, np.uint8)
            cv2.fillConvexPoly(mask, np.round(shrink).astype(np.int32), 1)
            vals = img[mask > 0]
            return (
                float(vals.mean())
                if vals.size
                else float(img[int(quad[:, 1].mean()), int(quad[:, 0].mean())])
            )

        return cell_mean(0, 0) < cell_mean(0, 1)

    def _detect_circles(self, img: NDArray[np.uint8]) -> Detection | None:
        size = (self.cols, self.rows)
        flags = cv2.CALIB_CB_ASYMMETRIC_GRID | cv2.CALIB_CB_CLUSTERING
        params = cv2.SimpleBlobDetector_Params()
        params.minArea = 4 if max(img.shape) < 400 else 10
        params.maxArea = float(img.shape[0] * img.shape[1]) / 20
        params.minThreshold, params.maxThreshold, params.thresholdStep = 10, 240, 5
        params.filterByConvexity = False
        params.filterByInertia = False
        blob = cv2.SimpleBlobDetector_create(params)
        scale = 4 if max(img.shape) < 400 else 1
        work = (
            cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_CUBIC)
            if scale > 1
            else img
        )
        if scale > 1:
            params.minArea *= scale * scale
            params.maxArea *= scale * scale
            blob = cv2.SimpleBlobDetector_create(params)
        for fl in (cv2.CALIB_CB_ASYMMETRIC_GRID, flags):
            ok, c = cv2.findCirclesGrid(work, size, None, fl, blob)
            if ok:
                px = (np.asarray(c, dtype=np.float64).reshape(-1, 2) + 0.5) / scale - 0.5
                return Detection(px, self.object_points.copy(), "findCirclesGrid(asymmetric)")
        return None

    def _detect_charuco(self, img: NDArray[np.uint8]) -> Detection | None:
        det = cv2.aruco.CharucoDetector(self.charuco())
        corners, ids, _, _ = det.detectBoard(img)
        if corners is None or ids is None or len(ids) < 6:
            return None
        ids = np.asarray(ids).reshape(-1)
        px = np.asarray(corners, dtype=np.float64).reshape(-1, 2)
        obj = self.object_points[ids]
        # Collinear corners cannot constrain a view.
        centred = obj[:, :2] - obj[:, :2].mean(axis=0)
        if np.linalg.svd(centred, compute_uv=False)[-1] < 1e-6 * self.size_m:
            return None
        return Detection(px, obj, "aruco.CharucoDetector", ids)


@dataclass(frozen=True, eq=False)
class Detection:
    """Board points found in one image.

    Attributes
    ----------
    pixels : ndarray, shape (N, 2)
        Image points (distorted pixels).
    object_points : ndarray, shape (N, 3)
        The matching board points, board frame, metres.
    method : str
        The OpenCV detector used.
    ids : ndarray, shape (N,), or None
        ChArUco corner ids.
    """

    pixels: Array
    object_points: Array
    method: str
    ids: NDArray[np.int_] | None = None


# ---------------------------------------------------------------------- parsing
_SPEC_RE = re.compile(r"^(?P<kind>[a-z]+):(?P<cols>\d+)x(?P<rows>\d+):(?P<rest>.+)$", re.IGNORECASE)


def parse_board_spec(spec: str, boards_dir: Path | None = None) -> Board:
    """A board from an inline spec (``chessboard:9x6:0.025``) or a board file.

    ``spec`` may be a path to a YAML board file, or a bare name looked up as
    ``<boards_dir>/<name>.yaml`` (by default ``calib/boards`` of the current directory, then the
    packaged board files). Raises :class:`CalibrationError`
    with one line saying what is wrong.
    """
    s = str(spec).strip()
    dirs = [LOCAL_BOARDS_DIR, DEFAULT_BOARDS_DIR] if boards_dir is None else [Path(boards_dir)]
    if ":" not in s:
        candidates = [Path(s)] if s.endswith((".yaml", ".yml")) else []
        candidates += [d / f"{s}.yaml" for d in dirs]
        for c in candidates:
            if c.is_file():
                return load_board_file(c)
        msg = (
            f"board {s!r}: not a board spec (e.g. chessboard:9x6:0.025, circles:4x11:0.02, "
            f"charuco:7x5:0.04:0.03) and no board file {candidates[-1]}"
        )
        raise CalibrationError(msg)
    m = _SPEC_RE.match(s)
    if m is None or m.group("kind").lower() not in KINDS:
        msg = (
            f"board {s!r}: expected KIND:COLSxROWS:SIZE with KIND one of {', '.join(KINDS)} "
            f"(e.g. chessboard:9x6:0.025)"
        )
        raise CalibrationError(msg)
    kind = m.group("kind").lower()
    parts = m.group("rest").split(":")
    try:
        size = float(parts[0])
        marker = float(parts[1]) if kind == "charuco" and len(parts) > 1 else 0.0
    except ValueError as err:
        msg = f"board {s!r}: sizes must be numbers of metres"
        raise CalibrationError(msg) from err
    if kind == "charuco" and len(parts) < 2:
        msg = f"board {s!r}: charuco needs SQUARE:MARKER sizes (e.g. charuco:7x5:0.04:0.03)"
        raise CalibrationError(msg)
    max_parts = 3 if kind == "charuco" else 1
    if len(parts) > max_parts:
        msg = f"board {s!r}: too many fields"
        raise CalibrationError(msg)
    kw: dict[str, Any] = {}
    if kind == "charuco" and len(parts) == 3:
        kw["dictionary"] = parts[2].upper()
    return Board(kind, int(m.group("cols")), int(m.group("rows")), size, marker, name=s, **kw)


def load_board_file(path: Path) -> Board:
    """Read a board file (YAML: ``spec`` or kind/cols/rows/size_m/..., optional ``T_board_nozzle``)."""
    path = Path(path)
    try:
        data = load_yaml_file(path)
    except (OSError, yaml.YAMLError, ValueError) as err:
        msg = f"{path}: cannot read board file ({str(err).splitlines()[0]})"
        raise CalibrationError(msg) from err
    if not isinstance(data, dict):
        msg = f"{path}: expected a mapping (spec: chessboard:9x6:0.025, ...)"
        raise CalibrationError(msg)
    if "spec" in data:
        base = parse_board_spec(str(data["spec"]))
        kind, cols, rows, size = base.kind, base.cols, base.rows, base.size_m
        marker, dictionary = base.marker_m, base.dictionary
    else:
        try:
            kind = str(data["kind"])
            cols, rows = int(data["cols"]), int(data["rows"])
            size = float(data["size_m"])
            marker = float(data.get("marker_m", 0.0))
        except (KeyError, TypeError, ValueError) as err:
            msg = f"{path}: needs spec, or kind, cols, rows, size_m ({err})"
            raise CalibrationError(msg) from err
        dictionary = str(data.get("dictionary", "DICT_4X4_50"))
    T = None
    if data.get("T_board_nozzle") is not None:
        try:
            T = check_transform(
                np.asarray(data["T_board_nozzle"], dtype=np.float64), f"{path}: T_board_nozzle"
            )
        except (TypeError, ValueError, GeometryError) as err:
            msg = f"{path}: T_board_nozzle: expected a rigid 4x4 matrix ({err})"
            raise CalibrationError(msg) from err
    return Board(
        kind, cols, rows, size, marker, dictionary, T, str(data.get("detector", "auto")), str(path)
    )


# ---------------------------------------------------------------------- images
def load_gray(path: Path) -> tuple[NDArray[np.uint8], bool]:
    """Read an image for board detection: 8-bit grey, and whether it was a 16-bit (thermal) image.

    16-bit radiometric images are stretched (1st–99.5th percentile) and inverted so hot is dark.
    Raises :class:`CalibrationError` for a missing, empty or undecodable file.
    """
    path = Path(path)
    if not path.is_file():
        msg = f"{path}: image not found"
        raise CalibrationError(msg)
    data = np.fromfile(path, dtype=np.uint8)
    img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if img is None:
        msg = f"{path}: not a readable image (corrupt, truncated or not an image)"
        raise CalibrationError(msg)
    return to_gray8(img)


def to_gray8(img: NDArray[Any]) -> tuple[NDArray[np.uint8], bool]:
    """An image array as 8-bit grey for detection (see :func:`load_gray`), and whether it was thermal."""
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY)
    if img.dtype == np.uint8:
        return np.ascontiguousarray(img), False
    f = img.astype(np.float64)
    lo, hi = np.percentile(f, [1.0, 99.5])
    if hi - lo < 1e-9:
        return np.full(f.shape, 128, np.uint8), True
    g = np.clip((f - lo) / (hi - lo), 0.0, 1.0)
    return np.ascontiguousarray(np.round(255 * (1.0 - g)).astype(np.uint8)), True
