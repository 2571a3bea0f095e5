"""Synthetic report inputs built here from scratch (sessions, fits, trial folders), and an
independent oracle for the re-projected silhouette of a fit's tube.

The oracle does not use flamectl's renderer: a pixel is in the silhouette iff its back-projected
ray meets one of densely sampled balls ``B(a + t (b − a), r_a + t (r_b − r_a))``. The convex hull
of two balls is exactly the union of those interpolated balls (a Minkowski combination), so the
only approximation is the sampling in t. The first segment is clipped by the half-space in front of
``center[0]`` (ray-interval ∩ half-space), as the spec's tube is cut flat there.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml
from numpy.typing import NDArray

from flamectl.geometry.camera import PinholeCamera
from flamectl.io.capture import SessionWriter

Array = NDArray[np.float64]

THRESHOLD_K = 373.15
GROUPS = ("light", "strong", "overall")


def cameras() -> dict[str, PinholeCamera]:
    K0 = np.array([[147.0, 0.0, 80.3], [0.0, 146.5, 61.1], [0.0, 0.0, 1.0]])
    K1 = np.array([[148.5, 0.0, 79.6], [0.0, 149.6, 59.5], [0.0, 0.0, 1.0]])
    return {
        "cam0": PinholeCamera(K0, np.array([-0.05, 0.002, 1e-5, 4e-4, 0.0]), 160, 120, "cam0"),
        "cam1": PinholeCamera(K1, np.array([-0.12, 0.03, -6e-4, 2e-4, 0.0]), 160, 120, "cam1"),
    }


def look_at(eye: Array, target: Array, up: Array = np.array([0.0, 0.0, 1.0])) -> Array:
    """T_cam_nozzle of a camera at ``eye`` looking at ``target`` (both in {H})."""
    z = target - eye
    z = z / np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-6:
        x = np.cross(z, np.array([1.0, 0.0, 0.0]))
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    R_h_c = np.column_stack([x, y, z])
    T = np.eye(4)
    T[:3, :3] = R_h_c.T
    T[:3, 3] = -R_h_c.T @ eye
    return T


def poses(rng: np.random.Generator) -> dict[str, Array]:
    az = rng.uniform(0.2, 1.2)
    eye0 = np.array([0.55 * np.cos(az), 0.55 * np.sin(az), 0.12 + rng.uniform(-0.05, 0.05)])
    eye1 = np.array([0.07, 0.02, -0.06])
    return {
        "cam0": look_at(eye0, np.array([0.0, 0.0, 0.13])),
        "cam1": look_at(eye1, np.array([0.0, 0.0, 0.14]), up=np.array([1.0, 0.0, 0.0])),
    }


def arc_tube(bend: float, length: float, r0: float, r1: float, n: int = 16) -> tuple[Array, Array]:
    """A circular arc from the nozzle tangent to +Z, bending towards +X by ``bend`` rad."""
    s = np.linspace(0.0, length, n)
    if abs(bend) < 1e-9:
        c = np.column_stack([0 * s, 0 * s, s])
    else:
        R = length / bend
        c = np.column_stack([R * (1 - np.cos(s / R)), 0 * s, R * np.sin(s / R)])
    return c, np.linspace(r0, r1, n)


def line_tube(tip: Array, r: float, n: int = 8) -> tuple[Array, Array]:
    t = np.linspace(0.0, 1.0, n)[:, None]
    return t * tip[None, :], np.full(n, r)


def pixel_rays(camera: PinholeCamera, T_cam_nozzle: Array) -> tuple[Array, Array]:
    """Ray origin (3,) and unit directions (H*W, 3) in {H} through every pixel centre."""
    v, u = np.mgrid[0 : camera.height, 0 : camera.width]
    px = np.column_stack([u.ravel(), v.ravel()]).astype(np.float64).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 60, 1e-12)
    n = cv2.undistortPoints(px, camera.K, camera.dist, R=np.eye(3), P=np.eye(3), criteria=crit)
    n = n.reshape(-1, 2)
    d_cam = np.column_stack([n, np.ones(len(n))])
    d_cam /= np.linalg.norm(d_cam, axis=1, keepdims=True)
    R = T_cam_nozzle[:3, :3]
    t = T_cam_nozzle[:3, 3]
    return -R.T @ t, d_cam @ R


def oracle_silhouette(
    center: Array, radius: Array, camera: PinholeCamera, T_cam_nozzle: Array, n_t: int = 16
) -> NDArray[np.bool_]:
    o, d_all = pixel_rays(camera, T_cam_nozzle)
    c = np.asarray(center, dtype=np.float64)
    r = np.asarray(radius, dtype=np.float64)
    # only rays that pass near the tube's bounding sphere can hit it
    m = c.mean(axis=0)
    R_b = float(np.max(np.linalg.norm(c - m, axis=1) + r))
    om = m - o
    along = d_all @ om
    near = (np.sum(om * om) - along**2 <= R_b * R_b * 1.0001) & (along + R_b > 0)
    d = d_all[near]
    hit = np.zeros(d.shape[0], dtype=bool)
    n0 = (c[1] - c[0]) / np.linalg.norm(c[1] - c[0])
    t = np.linspace(0.0, 1.0, n_t)
    for i in range(c.shape[0] - 1):
        balls = c[i] + t[:, None] * (c[i + 1] - c[i])
        radii = r[i] + t * (r[i + 1] - r[i])
        oc = balls - o  # (B, 3)
        b = d @ oc.T  # (P, B): ray parameter of the closest approach
        disc = b * b - np.sum(oc * oc, axis=1)[None, :] + radii[None, :] ** 2
        ok = disc >= 0
        sq = np.sqrt(np.where(ok, disc, 0.0))
        lo = np.maximum(b - sq, 0.0)
        hi = b + sq
        if i == 0:  # the flat cut: (o + λ d − c0) · n0 ≥ 0
            dn = d @ n0
            k = (c[0] - o) @ n0
            with np.errstate(divide="ignore", invalid="ignore"):
                lam = k / dn
            pos = dn > 1e-12
            neg = dn < -1e-12
            lo = np.where(pos[:, None], np.maximum(lo, lam[:, None]), lo)
            hi = np.where(neg[:, None], np.minimum(hi, lam[:, None]), hi)
            par = ~(pos | neg)
            if k > 0:  # a ray parallel to the plane behind it never enters
                ok &= ~par[:, None]
        hit |= np.any(ok & (hi >= lo) & (hi > 0), axis=1)
    out = np.zeros(d_all.shape[0], dtype=bool)
    out[near] = hit
    return out.reshape(camera.shape)


def scores(observed: NDArray[np.bool_], rendered: NDArray[np.bool_]) -> tuple[float, float]:
    inter = float(np.sum(observed & rendered))
    nr = float(np.sum(rendered))
    union = float(np.sum(observed | rendered))
    return (inter / nr if nr else 0.0), (inter / union if union else 1.0)


def expected_table_one(
    sources: list[tuple[Path, list[Path], str | None]],
) -> tuple[dict, dict]:
    """Table I computed independently from files: ``sources`` = (session folder, fits files,
    default wind label). Returns {(model, group): (n, n_failed, precision, iou)} and
    {(model, session, frame id): (precision, iou)}."""
    per_frame: dict[tuple[str, str, str], tuple[float, float]] = {}
    cells: dict[tuple[str, str], list] = {}
    for session, fits_files, default_wind in sources:
        meta = yaml.safe_load((session / "session.yaml").read_text())
        thr = float(meta["threshold_K"])
        scale = float(meta.get("thermal_scale_K", 0.01))
        cams = {
            n: PinholeCamera(
                np.array(b["K"], float), np.array(b["dist"], float), b["width"], b["height"]
            )
            for n, b in meta["cameras"].items()
        }
        frames = {}
        for line in (session / "frames.jsonl").read_text().splitlines():
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue
            frames[str(rec["id"])] = rec
        latest: dict[tuple[str, str], dict] = {}
        for fp in fits_files:
            for line in fp.read_text().splitlines():
                try:
                    rec = json.loads(line)
                except json.JSONDecodeError:
                    continue
                if str(rec["id"]) in frames:
                    latest[(rec.get("model", "unknown"), str(rec["id"]))] = rec
        for (m, fid), rec in latest.items():
            fr = frames[fid]
            wind = (fr.get("labels") or {}).get("wind") or default_wind
            groups = [g for g in GROUPS if g == "overall" or g == wind]
            for g in groups:
                cells.setdefault((m, g), [0, 0, [], []])
            if "error" in rec:
                for g in groups:
                    cells[(m, g)][1] += 1
                continue
            ps, ious = [], []
            for cam, rel in fr["images"].items():
                raw = cv2.imread(str(session / rel), cv2.IMREAD_UNCHANGED)
                observed = raw.astype(np.float64) * scale > thr
                T = np.array(fr["T_cam_nozzle"][cam], float)
                rendered = oracle_silhouette(
                    np.array(rec["center"], float), np.array(rec["radius"], float), cams[cam], T
                )
                p, i = scores(observed, rendered)
                ps.append(p)
                ious.append(i)
            per_frame[(m, str(session), fid)] = (float(np.mean(ps)), float(np.mean(ious)))
            for g in groups:
                c = cells[(m, g)]
                c[0] += 1
                c[2].append(np.mean(ps))
                c[3].append(np.mean(ious))
    out = {
        k: (n, nf, float(np.mean(p)) if p else None, float(np.mean(i)) if i else None)
        for k, (n, nf, p, i) in cells.items()
    }
    return out, per_frame


def thermal_image(
    mask: NDArray[np.bool_], rng: np.random.Generator, hot_spot: bool = False
) -> NDArray[np.float64]:
    img = 295.0 + rng.normal(0.0, 1.5, mask.shape)
    if hot_spot:  # something hot that is not the flame (a warm patch of ground)
        cy, cx = rng.integers(10, mask.shape[0] - 10), rng.integers(10, mask.shape[1] - 10)
        yy, xx = np.mgrid[0 : mask.shape[0], 0 : mask.shape[1]]
        img[(yy - cy) ** 2 + (xx - cx) ** 2 < 25] = 390.0
    img[mask] = 600.0 + rng.normal(0.0, 10.0, int(mask.sum()))
    return img


def fit_record(fid: str, model: str, center: Array, radius: Array, **extra: Any) -> dict[str, Any]:
    rec = {
        "id": fid,
        "model": model,
        "center": np.round(center, 6).tolist(),
        "radius": np.round(radius, 6).tolist(),
        # a deliberately wrong own score: the report must not copy it
        "score": {
            "cam0": {"precision": 0.123, "iou": 0.0456},
            "cam1": {"precision": 0.2, "iou": 0.1},
        },
        "ms": 1.0,
    }
    rec.update(extra)
    return rec


def write_session(
    root: Path,
    winds: list[str | None],
    seed: int = 0,
    models: tuple[str, ...] = ("arc", "line"),
    fits_dir: Path | None = None,
    fits_name: str = "fits-{model}.jsonl",
    error_frames: tuple[int, ...] = (),
) -> dict[str, dict[str, dict[str, Any]]]:
    """A session with one frame per wind label, and fits files per model.

    Returns ``{model: {frame id: record}}`` (what was written). ``fits_name`` may omit
    ``{model}`` (one file for all models, as a trial's ``fits.jsonl``).
    """
    rng = np.random.default_rng(seed)
    cams = cameras()
    fits: dict[str, dict[str, dict[str, Any]]] = {m: {} for m in models}
    with SessionWriter(root, cams, THRESHOLD_K) as w:
        for i, wind in enumerate(winds):
            bend = rng.uniform(0.05, 0.3) if wind == "light" else rng.uniform(0.5, 1.0)
            length = rng.uniform(0.18, 0.28)
            center, radius = arc_tube(
                bend, length, rng.uniform(0.008, 0.012), rng.uniform(0.02, 0.03)
            )
            T = poses(rng)
            images = {
                c: thermal_image(
                    oracle_silhouette(center, radius, cam, T[c]), rng, hot_spot=i % 2 == 1
                )
                for c, cam in cams.items()
            }
            fid = w.add(images, T, t=float(i), labels={"wind": wind} if wind else None)
            for m in models:
                if i in error_frames:
                    fits[m][fid] = {"id": fid, "model": m, "error": "no flame visible"}
                elif m == "arc":
                    c2, r2 = arc_tube(
                        bend * rng.uniform(0.8, 1.2),
                        length * rng.uniform(0.9, 1.1),
                        radius[0] * 1.1,
                        radius[-1] * 0.9,
                    )
                    fits[m][fid] = fit_record(fid, m, c2, r2, midpoint=c2[len(c2) // 2].tolist())
                elif m == "line":
                    c2, r2 = line_tube(center[-1] * rng.uniform(0.9, 1.1), float(radius.mean()))
                    fits[m][fid] = fit_record(fid, m, c2, r2)
                else:  # another model: a polyline through the truth with noise
                    c2 = center + rng.normal(0.0, 0.004, center.shape)
                    c2[0] = 0.0
                    fits[m][fid] = fit_record(fid, m, c2, radius * rng.uniform(0.8, 1.2))
    fdir = fits_dir or root
    if "{model}" in fits_name:
        for m, recs in fits.items():
            with open(fdir / fits_name.format(model=m), "w") as fh:
                for rec in recs.values():
                    fh.write(json.dumps(rec) + "\n")
    else:
        with open(fdir / fits_name, "w") as fh:
            for recs in fits.values():
                for rec in recs.values():
                    fh.write(json.dumps({**rec, "stage": "flame_fit", "used": True}) + "\n")
    return fits


def write_trial(
    root: Path,
    index: int,
    *,
    status: str = "ok",
    reason: str | None = None,
    precision: float | None = 0.9,
    offset_cm: float | None = 5.0,
    wind: str = "light",
    seed: int = 0,
    n_frames: int = 2,
    with_result: bool = True,
) -> Path:
    """A trial folder in the layout of ``flamectl/mission/trialdir.py`` (written by hand)."""
    root.mkdir(parents=True, exist_ok=True)
    info = {"trial": index, "seed": seed, "wind": wind, "flame_model": "arc"}
    (root / "trial.yaml").write_text(yaml.safe_dump(info))
    (root / "events.jsonl").write_text(
        json.dumps({"t": 0.0, "event": "trial_start", "wall": 0.0}) + "\n"
    )
    write_session(
        root / "capture",
        [None] * n_frames,
        seed=seed,
        models=("arc",),
        fits_dir=root,
        fits_name="fits.jsonl",
    )
    rng = np.random.default_rng(seed + 100)
    h, w = 240, 320
    color = np.full((h, w, 3), (40, 110, 60), dtype=np.uint8)  # BGR: soil-ish green
    color += rng.integers(0, 30, (h, w, 3), dtype=np.uint8)
    box = [100.0, 80.0, 180.0, 150.0]
    cv2.circle(color, (140, 115), 30, (30, 200, 40), -1)  # the weed
    hot = np.zeros((h, w), dtype=np.uint8)
    cv2.circle(hot, (145 + index, 118), 22, 255, -1)
    (root / "verify").mkdir(exist_ok=True)
    (root / "rgbd").mkdir(exist_ok=True)
    cv2.imwrite(str(root / "verify" / "closeup_rgb.png"), color)
    cv2.imwrite(str(root / "verify" / "hotspot_rgb.png"), hot)
    cv2.imwrite(str(root / "rgbd" / "000001_color.png"), color)
    cv2.imwrite(str(root / "rgbd" / "000001_depth.png"), np.full((h, w), 600, dtype=np.uint16))
    (root / "rgbd" / "frames.jsonl").write_text(
        json.dumps(
            {
                "id": "000001",
                "t": 1.0,
                "stage": "closeup",
                "color": "rgbd/000001_color.png",
                "depth": "rgbd/000001_depth.png",
                "depth_scale_m": 0.001,
            }
        )
        + "\n"
    )
    if with_result:
        result = {
            "trial": index,
            "status": status,
            "reason": reason,
            "precision": precision if status == "ok" else None,
            "center_offset_cm": offset_cm if status == "ok" else None,
            "weed_bbox": box,
            "hotspot_center": [145.0 + index, 118.0],
            "wind": wind,
        }
        (root / "result.json").write_text(json.dumps(result, indent=2))
    return root
