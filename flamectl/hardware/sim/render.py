"""Rendering the simulated scene into the thermal cameras and the RGB-D camera.

Every pixel's ray (precomputed once per camera through OpenCV's distortion model, so pixels land
where :meth:`PinholeCamera.project` puts them) is intersected with the scene's opaque surfaces:
the ground (soil temperature + flaming heat, or the albedo texture), the burner head and its neck,
people, calibration boards, the sky. The flame is a participating medium in front of them: its
blobs (:class:`~flamectl.hardware.sim.flame.FlameState`) are integrated along each ray in closed form
(the line integral of a 3-D Gaussian), as two layers (a hot narrow core and a cooler sheath);
radiance is mixed in the Lepton's band (Planck at 10 µm, :mod:`~.radiometry`),
``L = L_bg·e^{-τ} + L_flame·(1 - e^{-τ})``, and turned back into a brightness temperature. Then
optics blur, temporal noise, fixed-pattern noise, 0.01 K quantisation and saturation at 655.35 K.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from flamectl.geometry.board_render import render_reflectance
from flamectl.geometry.camera import PinholeCamera
from flamectl.geometry.transforms import invert
from flamectl.hardware.sim.field import Field, remap_points
from flamectl.hardware.sim.flame import FlameState
from flamectl.hardware.sim.mounts import BURNER_LENGTH_M, BURNER_RADIUS_M
from flamectl.hardware.sim.radiometry import (
    LAYERS,
    SATURATION_K,
    band_radiance,
    brightness_temperature,
)
from flamectl.hardware.sim.scene import SceneView

Array = NDArray[np.float64]

_FAR = 1e6


def _cylinder_hits(o: Array, d: Array, r: float, z0: float, z1: float) -> tuple[Array, Array]:
    """First hit distance of rays (origin o (3,), dirs d (P, 3)) with a z-axis cylinder side
    x²+y² = r², z0 ≤ z ≤ z1 (frame of the cylinder); returns (t, z) with t = inf for misses."""
    a = d[:, 0] ** 2 + d[:, 1] ** 2
    b = 2 * (o[0] * d[:, 0] + o[1] * d[:, 1])
    c = o[0] ** 2 + o[1] ** 2 - r * r
    disc = b * b - 4 * a * c
    t = np.full(d.shape[0], np.inf)
    z = np.zeros(d.shape[0])
    ok = (disc >= 0) & (a > 1e-12)
    sq = np.sqrt(np.where(ok, disc, 0.0))
    for sign in (-1.0, 1.0):
        with np.errstate(divide="ignore", invalid="ignore"):
            tt = (-b + sign * sq) / (2 * a)
        zz = o[2] + tt * d[:, 2]
        good = ok & (tt > 1e-4) & (zz >= z0) & (zz <= z1) & (tt < t)
        t = np.where(good, tt, t)
        z = np.where(good, zz, z)
    return t, z


class _Rays:
    def __init__(self, camera: PinholeCamera) -> None:
        self.camera = camera
        self.rays = np.asarray(camera.pixel_rays.reshape(-1, 3), dtype=np.float64)
        self.grid = np.arange(camera.width * camera.height).reshape(camera.height, camera.width)
        self.depth_per_t = self.rays[:, 2].copy()  # z of a unit ray: depth = t * z

    def world(self, T_world_cam: Array) -> tuple[Array, Array]:
        R = T_world_cam[:3, :3]
        return T_world_cam[:3, 3].copy(), self.rays @ R.T


def _board_reflectance(
    board: Any, camera: PinholeCamera, T_cam_board: Array
) -> tuple[Array, Array]:
    fn = getattr(board, "render_reflectance", None)
    if callable(fn):
        refl, cover = fn(camera, T_cam_board)
    else:  # a board pattern (e.g. flamectl.calibration.boards.Board)
        refl, cover = render_reflectance(board, camera, T_cam_board)
    return np.asarray(refl, dtype=np.float64).ravel(), np.asarray(cover, dtype=np.float64).ravel()


def _burner(
    scene: SceneView,
    T_h_w: Array,
    oh: Array,
    d_all: Array,
    cand: NDArray[np.intp],
    t: Array,
    temp: Array,
    col: NDArray[np.float32] | None,
) -> tuple[Array, Array, NDArray[np.float32] | None]:
    """Ray hits with the burner head (a hot steel cylinder), its face and its neck, for rays ``cand``."""
    if cand.size == 0:
        return t, temp, col
    dh = d_all[cand] @ T_h_w[:3, :3].T
    tb, zb = _cylinder_hits(oh, dh, BURNER_RADIUS_M, -BURNER_LENGTH_M, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        tf = np.where(np.abs(dh[:, 2]) > 1e-9, -oh[2] / dh[:, 2], np.inf)
    fx, fy = oh[0] + tf * dh[:, 0], oh[1] + tf * dh[:, 1]
    face = (tf > 1e-4) & (fx * fx + fy * fy <= BURNER_RADIUS_M**2) & (tf < tb)
    tb = np.where(face, tf, tb)
    zb = np.where(face, 0.0, zb)
    tn, zn = _cylinder_hits(oh, dh, 0.009, -BURNER_LENGTH_M - 0.08, -BURNER_LENGTH_M)
    neck = tn < tb
    tb = np.where(neck, tn, tb)
    hit = tb < t[cand]
    if np.any(hit):
        idx = cand[hit]
        z = np.where(neck, zn, zb)[hit]
        t[idx] = tb[hit]
        temp[idx] = (
            scene.ambient_K
            + 2.0
            + scene.burner_excess_K * np.exp(z / max(scene.burner_heated_m, 1e-3))
        )
        if col is not None:
            col[idx] = np.array([150.0, 150.0, 155.0], dtype=np.float32)
    return t, temp, col


def _plant_rays(rays: _Rays, T_world_cam: Array, fld: Field) -> list[tuple[int, NDArray[np.intp]]]:
    """For each plant in view: the rays (indices) inside its projected bounding box."""
    cam = rays.camera
    T_cw = invert(T_world_cam)
    out: list[tuple[int, NDArray[np.intp]]] = []
    grid = rays.grid
    for k, pl in enumerate(fld.plants):
        r = pl.radius_m
        corners = np.array(
            [
                [pl.x + sx * r, pl.y + sy * r, z]
                for sx in (-1, 1)
                for sy in (-1, 1)
                for z in (0.0, pl.height_m)
            ]
        )
        pc = corners @ T_cw[:3, :3].T + T_cw[:3, 3]
        if np.all(pc[:, 2] < 0.05):
            continue
        if np.any(pc[:, 2] < 0.05):
            out.append((k, grid.ravel()))
            continue
        u = cam.fx * pc[:, 0] / pc[:, 2] + cam.cx
        v = cam.fy * pc[:, 1] / pc[:, 2] + cam.cy
        pad = 3.0 + 0.1 * cam.width
        u0, u1 = (
            int(max(np.floor(u.min() - pad), 0)),
            int(min(np.ceil(u.max() + pad), cam.width - 1)),
        )
        v0, v1 = (
            int(max(np.floor(v.min() - pad), 0)),
            int(min(np.ceil(v.max() + pad), cam.height - 1)),
        )
        if u1 < u0 or v1 < v0:
            continue
        out.append((k, grid[v0 : v1 + 1, u0 : u1 + 1].ravel()))
    return out


def _opaque(
    rays: _Rays, T_world_cam: Array, scene: SceneView, *, color: bool
) -> tuple[Array, Array, NDArray[np.float32] | None]:
    """Per pixel: distance t to the first opaque surface, its temperature (K), and colour (BGR)."""
    o, d = rays.world(T_world_cam)
    P = d.shape[0]
    fld = scene.field
    t = np.full(P, _FAR)
    # sky
    elev = np.clip(d[:, 2], 0.0, 1.0)
    temp = scene.sky_K + (scene.ambient_K - 6.0 - scene.sky_K) * np.exp(-elev / 0.12)
    col = None
    if color:
        sky = np.array([235.0, 206.0, 150.0], dtype=np.float32)
        col = np.tile(sky, (P, 1))
    # ground (flat z = 0), the plants standing on it as flat canopies at their height (one
    # refinement: a ray that meets a canopy's plane inside its footprint stops there). Both cameras
    # see the canopies where they are: the thermal camera the heat left on a leaf at the leaf, as
    # the colour and depth cameras see the leaf.
    down = d[:, 2] < -1e-6
    with np.errstate(divide="ignore", invalid="ignore"):
        tg = np.where(down, -o[2] / d[:, 2], _FAR)
    idx = np.flatnonzero(down & (tg < 60.0))
    if idx.size:
        t_hit = tg[idx].copy()
        pos = np.full(P, -1, np.intp)
        pos[idx] = np.arange(idx.size)
        for k, rr in _plant_rays(rays, T_world_cam, fld):
            rr = rr[pos[rr] >= 0]
            if rr.size == 0:
                continue
            pl = fld.plants[k]
            with np.errstate(divide="ignore", invalid="ignore"):
                tp = (pl.height_m - o[2]) / d[rr, 2]
            px_, py_ = o[0] + tp * d[rr, 0], o[1] + tp * d[rr, 1]
            cx_, cy_ = fld.cell_of(px_, py_)
            ci = np.clip(np.rint(cx_).astype(np.intp), 0, fld.shape[1] - 1)
            ri = np.clip(np.rint(cy_).astype(np.intp), 0, fld.shape[0] - 1)
            j = pos[rr]
            hit_p = (tp > 0) & (tp < t_hit[j]) & (fld.plant_id[ri, ci] == k)
            t_hit[j[hit_p]] = tp[hit_p]
        x2, y2 = o[0] + t_hit * d[idx, 0], o[1] + t_hit * d[idx, 1]
        t[idx] = t_hit
        temp[idx] = fld.ground_temperature(x2, y2).astype(np.float64)
        if color and col is not None:
            tx = ((x2 - fld.origin[0] + 0.5 * fld.res_m) / fld.tex_res_m - 0.5).astype(np.float32)
            ty = ((y2 - fld.origin[1] + 0.5 * fld.res_m) / fld.tex_res_m - 0.5).astype(np.float32)
            canopy = t_hit < tg[idx] - 1e-9
            c = np.empty((idx.size, 3), np.float32)
            if np.any(canopy):
                c[canopy] = remap_points(
                    fld.albedo_bgr, tx[canopy], ty[canopy], (70, 95, 120)
                ).reshape(-1, 3)
            if np.any(~canopy):
                c[~canopy] = remap_points(
                    fld.soil_bgr, tx[~canopy], ty[~canopy], (70, 95, 120)
                ).reshape(-1, 3)
            col[idx] = c
    # people
    for person in scene.persons:
        oc = o - np.array([person.position[0], person.position[1], 0.0])
        tp, zp = _cylinder_hits(oc, d, person.radius_m, 0.0, person.height_m)
        hit = tp < t
        if np.any(hit):
            t = np.where(hit, tp, t)
            # skin (head) warmer than clothing
            tk = np.where(zp > person.height_m - 0.25, person.temp_K + 2.0, person.temp_K - 3.0)
            temp = np.where(hit, tk, temp)
            if color and col is not None:
                col[hit] = np.array([90.0, 60.0, 40.0], dtype=np.float32)
    # burner head and its neck (frame {H}: the head along -Z ending at the nozzle tip); only rays
    # within the angular radius of its bounding sphere are tested
    T_h_w = invert(scene.T_world_nozzle)
    oh = T_h_w[:3, :3] @ o + T_h_w[:3, 3]
    c_h = np.array([0.0, 0.0, -0.5 * (BURNER_LENGTH_M + 0.08)])
    r_b = float(np.hypot(0.5 * (BURNER_LENGTH_M + 0.08), BURNER_RADIUS_M)) + 1e-3
    to_c = scene.T_world_nozzle[:3, :3] @ c_h + scene.T_world_nozzle[:3, 3] - o
    dist_c = float(np.linalg.norm(to_c))
    if dist_c > r_b:
        cos_max = np.sqrt(max(1.0 - (r_b / dist_c) ** 2, 0.0))
        cand = np.flatnonzero(d @ (to_c / dist_c) >= cos_max - 1e-6)
    else:
        cand = np.arange(P)
    t, temp, col = _burner(scene, T_h_w, oh, d, cand, t, temp, col)
    # boards
    for placement, T_world_board in scene.boards:
        T_board_w = invert(T_world_board)
        ob = T_board_w[:3, :3] @ o + T_board_w[:3, 3]
        db = d @ T_board_w[:3, :3].T
        with np.errstate(divide="ignore", invalid="ignore"):
            tt = np.where(np.abs(db[:, 2]) > 1e-9, -ob[2] / db[:, 2], np.inf)
        T_cam_board = invert(T_world_cam) @ T_world_board
        refl, cover = _board_reflectance(placement.board, rays.camera, T_cam_board)
        vis = (cover > 0) & (tt > 1e-4) & (tt < t)
        if not np.any(vis):
            continue
        cv = np.where(vis, cover, 0.0)
        if placement.heated:
            hot = placement.hot_K if placement.hot_K is not None else scene.ambient_K + 25.0
            bg = scene.ambient_K + 0.2 * (hot - scene.ambient_K)
            tboard = hot + (bg - hot) * refl
        else:
            tboard = np.full(P, scene.ambient_K)
        temp = temp * (1 - cv) + tboard * cv
        t = np.where(vis & (cover > 0.5), tt, t)
        if color and col is not None:
            g = (30.0 + 190.0 * refl) if placement.printed else np.full(P, 120.0)
            col = col * (1 - cv[:, None]) + (g[:, None] * cv[:, None]).astype(np.float32)
    return t, temp, (None if col is None else np.asarray(col, dtype=np.float32))


def flame_optics(
    o: Array,
    d: Array,
    t_bg: Array,
    flame: FlameState,
    boxes: list[NDArray[np.intp]] | None = None,
) -> tuple[Array, Array]:
    """Optical depth τ (P,) and emitted band radiance Σ τ_k·B(T_k) (P,) of the flame along rays
    from ``o`` (3,) in directions ``d`` (P, 3) (unit), stopped by opaque surfaces at ``t_bg`` (P,).

    Closed form per blob: for a Gaussian with precision A along the ray o + t·d,
    ``∫ exp(-½ q) dt = sqrt(2π/a)·exp(-½(c - b²/a))`` with ``a = dᵀAd``, ``b = dᵀA(o-μ)``,
    ``c = (o-μ)ᵀA(o-μ)``; a blob is hidden where an opaque surface is nearer than its closest
    approach ``-b/a`` (smoothly over ±σ). ``boxes[k]`` optionally lists the rays blob k can reach
    (default: all)."""
    P = d.shape[0]
    tau = np.zeros(P)
    lsum = np.zeros(P)
    if flame.n == 0:
        return tau, lsum
    d32 = d.astype(np.float32)
    m = o[None, :] - flame.centers  # (N, 3)
    it_t = 1.0 / flame.sigma_t**2
    it_a = 1.0 / flame.sigma_a**2
    it_b = 1.0 / flame.sigma_b**2
    mt = np.sum(m * flame.axis_t, axis=1)
    ma = np.sum(m * flame.axis_a, axis=1)
    mb = np.sum(m * flame.axis_b, axis=1)
    for k in range(flame.n):
        if flame.excess_K[k] <= 1.0:
            continue
        idx = None if boxes is None else boxes[k]
        if idx is not None and idx.size == 0:
            continue
        dk = d32 if idx is None else d32[idx]
        M3 = np.column_stack([flame.axis_t[k], flame.axis_a[k], flame.axis_b[k]]).astype(np.float32)
        pr = dk @ M3
        pt, pa, pb = pr[:, 0], pr[:, 1], pr[:, 2]
        at = pt * pt * np.float32(it_t[k])
        ax = pa * pa * np.float32(it_a[k]) + pb * pb * np.float32(it_b[k])
        bt = pt * np.float32(mt[k] * it_t[k])
        bx = pa * np.float32(ma[k] * it_a[k]) + pb * np.float32(mb[k] * it_b[k])
        ct = float(mt[k] ** 2 * it_t[k])
        cx = float(ma[k] ** 2 * it_a[k] + mb[k] ** 2 * it_b[k])
        tb = t_bg if idx is None else t_bg[idx]
        acc_tau = None
        acc_l = None
        for scale, frac, share in LAYERS:
            s2 = np.float32(1.0 / (scale * scale))
            av = at + ax * s2
            bv = bt + bx * s2
            e = np.float32(ct + cx * s2) - bv * bv / av
            if float(np.min(e)) > 60.0:
                continue
            g = np.sqrt(np.float32(2 * np.pi) / av) * np.exp(
                np.float32(-0.5) * np.maximum(e, np.float32(0.0))
            )
            g *= np.float32(share * flame.absorption_per_m[k] * flame.weight[k] * s2)
            # occlusion by opaque surfaces nearer than the blob
            tstar = -bv / av
            near = tb < float(np.max(tstar)) + 4.0 / float(np.sqrt(np.min(av)))
            if np.any(near):
                vis = np.clip((tb[near] - tstar[near]) * np.sqrt(av[near]) / 2.0 + 0.5, 0.0, 1.0)
                g[near] *= vis.astype(np.float32)
            g *= (tstar > 0).astype(np.float32)
            L_k = float(band_radiance(np.array(flame.ambient_K + frac * flame.excess_K[k])))
            acc_tau = g if acc_tau is None else acc_tau + g
            acc_l = g * np.float32(L_k) if acc_l is None else acc_l + g * np.float32(L_k)
        if acc_tau is None:
            continue
        if idx is None:
            tau += acc_tau
            lsum += acc_l
        else:
            tau[idx] += acc_tau
            lsum[idx] += acc_l
    return tau, lsum


class ThermalRenderer:
    """A Lepton 3.5 seeing the scene (true intrinsics; noise drawn from its own generator)."""

    def __init__(
        self,
        camera: PinholeCamera,
        rng: np.random.Generator,
        *,
        noise_K: float = 0.05,
        fpn_K: float = 0.12,
        offset_K: float = 0.0,
        blur_px: float = 0.6,
    ) -> None:
        self.camera = camera
        self._rays = _Rays(camera)
        self.rng = rng
        self.noise_K = noise_K
        H, W = camera.height, camera.width
        self.fpn = (
            fpn_K * 0.6 * rng.standard_normal((1, W))
            + fpn_K * 0.4 * rng.standard_normal((H, 1))
            + fpn_K * 0.5 * rng.standard_normal((H, W))
        ).astype(np.float32) + np.float32(offset_K)
        self.blur_px = blur_px
        # ray pyramid for the flame: full, half and quarter resolution (pixel centres consistent
        # with cv2.resize's linear upsampling)
        self._levels = [self._rays] + [_Rays(camera.scaled(0.5**k)) for k in (1, 2)]
        self._grids = [
            np.arange(r.camera.width * r.camera.height).reshape(r.camera.height, r.camera.width)
            for r in self._levels
        ]

    def _flame(self, T_world_cam: Array, flame: FlameState, t_bg: Array) -> tuple[Array, Array]:
        cam = self.camera
        boxes, levels = self._flame_boxes(T_world_cam, flame)
        tau = np.zeros(cam.width * cam.height)
        lsum = np.zeros_like(tau)
        tb_img = t_bg.reshape(cam.height, cam.width)
        for lvl in (0, 1, 2):
            sel = [b if levels[k] == lvl else b[:0] for k, b in enumerate(boxes)]
            if not any(b.size for b in sel):
                continue
            rays = self._levels[lvl]
            o, d = rays.world(T_world_cam)
            if lvl == 0:
                tb = t_bg
            else:  # nearest opaque surface in each block (conservative occlusion)
                f = 2**lvl
                Hl, Wl = rays.camera.height, rays.camera.width
                tb = tb_img[: Hl * f, : Wl * f].reshape(Hl, f, Wl, f).min(axis=(1, 3)).ravel()
            t_l, l_l = flame_optics(o, d, tb, flame, sel)
            if lvl == 0:
                tau += t_l
                lsum += l_l
            else:
                Hl, Wl = rays.camera.height, rays.camera.width
                size = (cam.width, cam.height)
                tau += cv2.resize(
                    t_l.reshape(Hl, Wl).astype(np.float32), size, interpolation=cv2.INTER_LINEAR
                ).ravel()
                lsum += cv2.resize(
                    l_l.reshape(Hl, Wl).astype(np.float32), size, interpolation=cv2.INTER_LINEAR
                ).ravel()
        return tau, lsum

    def _flame_boxes(
        self, T_world_cam: Array, flame: FlameState
    ) -> tuple[list[NDArray[np.intp]], list[int]]:
        """Per blob: the pyramid level it is integrated at (0 full, 1 half, 2 quarter resolution,
        by its size in the image) and the pixels of that level its 3.5σ sphere can touch."""
        cam = self.camera
        T_cw = invert(T_world_cam)
        Pc = flame.centers @ T_cw[:3, :3].T + T_cw[:3, 3]
        r = 3.5 * np.maximum(flame.sigma_t, np.maximum(flame.sigma_a, flame.sigma_b))
        small = np.minimum(flame.sigma_a, flame.sigma_b)
        empty = np.zeros(0, np.intp)
        boxes: list[NDArray[np.intp]] = []
        levels: list[int] = []
        for k in range(flame.n):
            z = Pc[k, 2]
            if flame.excess_K[k] <= 1.0 or z < -r[k]:
                boxes.append(empty)
                levels.append(0)
                continue
            sig_px = cam.fx * small[k] / max(z, 1e-3)
            lvl = 0 if sig_px < 3.0 else (1 if sig_px < 7.0 else 2)
            grid, f = self._grids[lvl], 0.5**lvl
            Hl, Wl = grid.shape
            levels.append(lvl)
            if z < r[k] + 0.01:  # around the camera plane: everything
                boxes.append(grid.ravel())
                continue
            u = cam.fx * Pc[k, 0] / z + cam.cx
            v = cam.fy * Pc[k, 1] / z + cam.cy
            rr = cam.fx * r[k] / np.sqrt(max(z * z - r[k] * r[k], 1e-6))
            off = abs(u - cam.cx) + abs(v - cam.cy)
            pad = 2.0 + 0.15 * off * off / cam.width  # barrel distortion pulls the corners in
            u0 = int(max(np.floor((u - rr - pad) * f), 0))
            u1 = int(min(np.ceil((u + rr + pad) * f), Wl - 1))
            v0 = int(max(np.floor((v - rr - pad) * f), 0))
            v1 = int(min(np.ceil((v + rr + pad) * f), Hl - 1))
            boxes.append(empty if (u1 < u0 or v1 < v0) else grid[v0 : v1 + 1, u0 : u1 + 1].ravel())
        return boxes, levels

    def render(
        self, T_world_cam: Array, scene: SceneView, drift_K: float = 0.0
    ) -> NDArray[np.float32]:
        cam = self.camera
        t_bg, temp_bg, _ = _opaque(self._rays, T_world_cam, scene, color=False)
        L = band_radiance(temp_bg)
        if scene.flame is not None:
            tau, lsum = self._flame(T_world_cam, scene.flame, t_bg)
            with np.errstate(divide="ignore", invalid="ignore"):
                frac = np.where(tau > 1e-9, -np.expm1(-tau) / tau, 1.0)
            L = L * np.exp(-tau) + lsum * frac
        Limg = L.reshape(cam.height, cam.width).astype(np.float32)
        if self.blur_px > 0:
            Limg = cv2.GaussianBlur(Limg, (0, 0), self.blur_px)
        T = brightness_temperature(Limg).astype(np.float32)
        T += self.fpn + np.float32(drift_K)
        if self.noise_K > 0:
            T += (self.noise_K * self.rng.standard_normal(T.shape)).astype(np.float32)
        T = np.round(T / np.float32(0.01)) * np.float32(0.01)
        return np.clip(T, 0.0, SATURATION_K).astype(np.float32)


class RgbdRenderer:
    """A RealSense D435-like colour + aligned depth camera."""

    def __init__(
        self,
        camera: PinholeCamera,
        rng: np.random.Generator,
        *,
        depth_noise_m: float = 0.002,
        color_noise: float = 2.0,
        min_depth_m: float = 0.17,
        max_depth_m: float = 8.0,
        dropout: float = 0.01,
    ) -> None:
        self.camera = camera
        self._rays = _Rays(camera)
        self.rng = rng
        self.depth_noise_m = depth_noise_m
        self.color_noise = color_noise
        self.min_depth_m = min_depth_m
        self.max_depth_m = max_depth_m
        self.dropout = dropout

    def render(
        self, T_world_cam: Array, scene: SceneView
    ) -> tuple[NDArray[np.uint8], NDArray[np.float32]]:
        cam = self.camera
        t, _, col = _opaque(self._rays, T_world_cam, scene, color=True)
        assert col is not None
        z = t * self._rays.depth_per_t
        # stereo depth noise grows with the square of the distance
        z = z + self.rng.standard_normal(z.shape) * (self.depth_noise_m * (1.0 + z * z))
        bad = (
            (z < self.min_depth_m)
            | (z > self.max_depth_m)
            | (self.rng.random(z.shape) < self.dropout)
        )
        depth = np.where(bad, 0.0, z).reshape(cam.height, cam.width).astype(np.float32)
        img = col.reshape(cam.height, cam.width, 3)
        if self.color_noise > 0:
            img = img + self.color_noise * self.rng.standard_normal(img.shape).astype(np.float32)
        return np.clip(np.rint(img), 0, 255).astype(np.uint8), depth
