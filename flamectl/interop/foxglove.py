"""Foxglove's well-known message schemas, hand-registered as JSON Schema, and message builders.

The schema *names* and field names are those of Foxglove's schema set (``foxglove.RawImage``,
``foxglove.CompressedImage``, ``foxglove.CameraCalibration``, ``foxglove.FrameTransform``,
``foxglove.SceneUpdate``, ``foxglove.Log``): Foxglove recognises a channel by its schema name, and
the JSON encoding writes ``bytes`` fields as base64 strings. Hand-written rather than taken from
``foxglove-sdk`` so that export needs only the small ``mcap`` package; the schemas below list the
fields flamectl writes (a JSON Schema with fewer optional properties is still the same message).
Pure: builds plain dicts, imports no I/O library.
"""

from __future__ import annotations

import base64
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flamectl.geometry.camera import PinholeCamera
from flamectl.geometry.transforms import quat_from_matrix

_TIME = {
    "type": "object",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0},
    },
}
_VEC3 = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_QUAT = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}
_POSE = {"type": "object", "properties": {"position": _VEC3, "orientation": _QUAT}}
_COLOR = {"type": "object", "properties": {k: {"type": "number"} for k in "rgba"}}
_BYTES = {"type": "string", "contentEncoding": "base64"}
_NUMS = {"type": "array", "items": {"type": "number"}}
_STR = {"type": "string"}
_INT = {"type": "integer"}


def _obj(**props: Any) -> dict[str, Any]:
    return {"type": "object", "properties": props}


_PRIM_TRIANGLES = _obj(
    pose=_POSE,
    points={"type": "array", "items": _VEC3},
    color=_COLOR,
    colors={"type": "array", "items": _COLOR},
    indices={"type": "array", "items": {"type": "integer", "minimum": 0}},
)
_PRIM_SPHERE = _obj(pose=_POSE, size=_VEC3, color=_COLOR)
_PRIM_CYLINDER = _obj(
    pose=_POSE,
    size=_VEC3,
    bottom_scale={"type": "number"},
    top_scale={"type": "number"},
    color=_COLOR,
)
_ENTITY = _obj(
    timestamp=_TIME,
    frame_id=_STR,
    id=_STR,
    lifetime=_TIME,
    frame_locked={"type": "boolean"},
    metadata={"type": "array", "items": _obj(key=_STR, value=_STR)},
    triangles={"type": "array", "items": _PRIM_TRIANGLES},
    spheres={"type": "array", "items": _PRIM_SPHERE},
    cylinders={"type": "array", "items": _PRIM_CYLINDER},
)

SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.RawImage": _obj(
        timestamp=_TIME,
        frame_id=_STR,
        width=_INT,
        height=_INT,
        encoding=_STR,
        step=_INT,
        data=_BYTES,
    ),
    "foxglove.CompressedImage": _obj(timestamp=_TIME, frame_id=_STR, data=_BYTES, format=_STR),
    "foxglove.CameraCalibration": _obj(
        timestamp=_TIME,
        frame_id=_STR,
        width=_INT,
        height=_INT,
        distortion_model=_STR,
        D=_NUMS,
        K=_NUMS,
        R=_NUMS,
        P=_NUMS,
    ),
    "foxglove.FrameTransform": _obj(
        timestamp=_TIME,
        parent_frame_id=_STR,
        child_frame_id=_STR,
        translation=_VEC3,
        rotation=_QUAT,
    ),
    "foxglove.SceneUpdate": _obj(
        deletions={"type": "array", "items": _obj(timestamp=_TIME, type=_INT, id=_STR)},
        entities={"type": "array", "items": _ENTITY},
    ),
    "foxglove.Log": _obj(
        timestamp=_TIME,
        level={
            "type": "integer",
            "description": "0 UNKNOWN, 1 DEBUG, 2 INFO, 3 WARNING, 4 ERROR, 5 FATAL",
        },
        message=_STR,
        name=_STR,
        file=_STR,
        line={"type": "integer", "minimum": 0},
    ),
    # flamectl's own per-frame record (id, t, labels, gravity, unknown keys) so that an import of
    # the file gives the session back as it was; Foxglove shows it as a plain JSON message
    "flamectl.Frame": {"type": "object", "additionalProperties": True},
}

LOG_INFO, LOG_WARNING, LOG_ERROR = 2, 3, 4


def stamp(t_ns: int) -> dict[str, int]:
    return {"sec": int(t_ns) // 1_000_000_000, "nsec": int(t_ns) % 1_000_000_000}


def raw_image_mono16(t_ns: int, frame_id: str, counts: NDArray[np.uint16]) -> dict[str, Any]:
    """A 16-bit radiometric image (little-endian counts)."""
    h, w = counts.shape
    data = np.ascontiguousarray(counts, dtype="<u2").tobytes()
    return {
        "timestamp": stamp(t_ns),
        "frame_id": frame_id,
        "width": int(w),
        "height": int(h),
        "encoding": "mono16",
        "step": 2 * int(w),
        "data": base64.b64encode(data).decode("ascii"),
    }


def raw_image(t_ns: int, frame_id: str, img: NDArray[Any], encoding: str) -> dict[str, Any]:
    h, w = img.shape[:2]
    data = np.ascontiguousarray(img).tobytes()
    return {
        "timestamp": stamp(t_ns),
        "frame_id": frame_id,
        "width": int(w),
        "height": int(h),
        "encoding": encoding,
        "step": len(data) // int(h),
        "data": base64.b64encode(data).decode("ascii"),
    }


def compressed_image(t_ns: int, frame_id: str, data: bytes, fmt: str) -> dict[str, Any]:
    return {
        "timestamp": stamp(t_ns),
        "frame_id": frame_id,
        "data": base64.b64encode(data).decode("ascii"),
        "format": fmt,
    }


def camera_calibration(t_ns: int, frame_id: str, cam: PinholeCamera) -> dict[str, Any]:
    dist = [float(v) for v in cam.dist]
    P = np.zeros((3, 4))
    P[:, :3] = cam.K
    return {
        "timestamp": stamp(t_ns),
        "frame_id": frame_id,
        "width": cam.width,
        "height": cam.height,
        "distortion_model": "rational_polynomial" if len(dist) == 8 else "plumb_bob",
        "D": dist,
        "K": [float(v) for v in cam.K.ravel()],
        "R": [float(v) for v in np.eye(3).ravel()],
        "P": [float(v) for v in P.ravel()],
    }


def frame_transform(
    t_ns: int, parent: str, child: str, T_parent_child: NDArray[np.float64]
) -> dict[str, Any]:
    q = quat_from_matrix(T_parent_child)
    t = T_parent_child[:3, 3]
    return {
        "timestamp": stamp(t_ns),
        "parent_frame_id": parent,
        "child_frame_id": child,
        "translation": {"x": float(t[0]), "y": float(t[1]), "z": float(t[2])},
        "rotation": {"x": float(q[0]), "y": float(q[1]), "z": float(q[2]), "w": float(q[3])},
    }


def tube_mesh(
    center: NDArray[np.float64], radius: NDArray[np.float64], sides: int = 16
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """The flame tube as a closed triangle mesh: a ring of ``sides`` vertices per centre point in
    the plane normal to the curve there, the rings joined by quads, a flat cap at the nozzle and a
    point cap at the tip. Returns (vertices (n, 3), triangle indices (m, 3))."""
    c = np.asarray(center, dtype=np.float64).reshape(-1, 3)
    r = np.asarray(radius, dtype=np.float64).reshape(-1)
    n = len(c)
    tang = np.gradient(c, axis=0) if n > 1 else np.array([[0.0, 0.0, 1.0]])
    tang /= np.maximum(np.linalg.norm(tang, axis=1, keepdims=True), 1e-12)
    ang = np.linspace(0.0, 2 * np.pi, sides, endpoint=False)
    verts, tris = [], []
    ref = np.array([1.0, 0.0, 0.0])
    for i in range(n):
        t = tang[i]
        u = np.cross(t, ref if abs(t @ ref) < 0.9 else np.array([0.0, 1.0, 0.0]))
        u /= np.linalg.norm(u)
        v = np.cross(t, u)
        ref = u  # carry the frame along the curve: rings do not twist
        verts.append(c[i] + r[i] * (np.outer(np.cos(ang), u) + np.outer(np.sin(ang), v)))
    V = np.concatenate([*verts, c[:1], c[-1:] + tang[-1] * r[-1]])
    base, tip = n * sides, n * sides + 1
    for i in range(n - 1):
        for k in range(sides):
            a, b = i * sides + k, i * sides + (k + 1) % sides
            tris += [(a, b, b + sides), (a, b + sides, a + sides)]
    for k in range(sides):
        tris.append((base, (k + 1) % sides, k))
        a, b = (n - 1) * sides + k, (n - 1) * sides + (k + 1) % sides
        tris.append((a, b, tip))
    return V, np.asarray(tris, dtype=np.int64)


def _pose_identity() -> dict[str, Any]:
    return {
        "position": {"x": 0.0, "y": 0.0, "z": 0.0},
        "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
    }


def flame_entity(
    t_ns: int,
    entity_id: str,
    center: Any,
    radius: Any,
    metadata: dict[str, str],
    frame_id: str = "nozzle",
) -> dict[str, Any]:
    """A SceneUpdate with the fitted flame tube as one triangle list in the nozzle frame."""
    V, F = tube_mesh(np.asarray(center, dtype=np.float64), np.asarray(radius, dtype=np.float64))
    return {
        "deletions": [],
        "entities": [
            {
                "timestamp": stamp(t_ns),
                "frame_id": frame_id,
                "id": entity_id,
                "lifetime": {"sec": 0, "nsec": 0},
                "frame_locked": True,
                "metadata": [{"key": k, "value": str(v)} for k, v in metadata.items()],
                "triangles": [
                    {
                        "pose": _pose_identity(),
                        "points": [
                            {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])} for p in V
                        ],
                        "color": {"r": 1.0, "g": 0.45, "b": 0.0, "a": 0.6},
                        "colors": [],
                        "indices": [int(i) for i in F.ravel()],
                    }
                ],
                "spheres": [],
                "cylinders": [],
            }
        ],
    }


def marker_entity(
    t_ns: int,
    entity_id: str,
    frame_id: str,
    position: Any,
    diameter_m: float,
    rgba: tuple[float, float, float, float],
    kind: str,
    metadata: dict[str, str],
) -> dict[str, Any]:
    """A SceneUpdate with one sphere (hot spot) or flat cylinder (weed) at ``position``."""
    p = [float(v) for v in position]
    pose = _pose_identity()
    pose["position"] = {"x": p[0], "y": p[1], "z": p[2]}
    color = dict(zip("rgba", rgba, strict=True))
    prim: dict[str, Any] = {
        "pose": pose,
        "size": {
            "x": diameter_m,
            "y": diameter_m,
            "z": 0.01 if kind == "cylinders" else diameter_m,
        },
        "color": color,
    }
    if kind == "cylinders":
        prim.update(bottom_scale=1.0, top_scale=1.0)
    ent: dict[str, Any] = {
        "timestamp": stamp(t_ns),
        "frame_id": frame_id,
        "id": entity_id,
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": False,
        "metadata": [{"key": k, "value": str(v)} for k, v in metadata.items()],
        "triangles": [],
        "spheres": [],
        "cylinders": [],
    }
    ent[kind] = [prim]
    return {"deletions": [], "entities": [ent]}


def log_message(t_ns: int, level: int, message: str, name: str) -> dict[str, Any]:
    return {
        "timestamp": stamp(t_ns),
        "level": level,
        "message": message,
        "name": name,
        "file": "",
        "line": 0,
    }
