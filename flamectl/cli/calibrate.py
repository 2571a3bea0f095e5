"""`flamectl calibrate`: camera intrinsics, nozzle-board extrinsics, hand-eye data collection and
hand-eye calibration. Thin: parse, call :mod:`flamectl.calibration`, print tables."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer
from rich.table import Table

from flamectl.cli.common import ConfigOpt, SeedOpt, console, err_console, get_config
from flamectl.errors import CalibrationError

app = typer.Typer(
    help="Calibrate cameras: intrinsics, camera-to-nozzle (nozzle board) and hand-eye.",
    no_args_is_help=True,
)

BoardOpt = Annotated[
    str,
    typer.Option(
        "--board",
        "-b",
        help="Board: a file under calib/boards/ (name or path) or inline, e.g. chessboard:9x6:0.025 "
        "(inner corners, metres), circles:4x11:0.02, charuco:7x5:0.04:0.03.",
    ),
]
CameraOpt = Annotated[
    str, typer.Option("--camera", help="Camera name in the config: cam0, cam1 or rgbd.")
]
IntrinsicsOpt = Annotated[
    Path | None,
    typer.Option(
        "--intrinsics",
        help="Calibration file with the camera's intrinsics. Default: the config's file for --camera.",
    ),
]


def _warn(msg: str) -> None:
    err_console.print(f"[yellow]warning:[/yellow] {msg}", highlight=False, soft_wrap=True)


def _camera_file(camera: str, config: Path | None) -> Path:
    cfg = get_config(config, check_files=False)
    section = getattr(cfg.cameras, camera, None) if camera in ("cam0", "cam1", "rgbd") else None
    if section is None:
        msg = f"camera {camera!r} is not in the config (cam0, cam1{', rgbd' if cfg.cameras.rgbd else ''})"
        raise CalibrationError(msg)
    return Path(section.calibration)


def _load_intrinsics(camera: str, intrinsics: Path | None, config: Path | None) -> tuple[Any, Path]:
    from flamectl.io.calibfile import load_calibration

    path = intrinsics if intrinsics is not None else _camera_file(camera, config)
    cal = load_calibration(path, camera)
    if cal.camera is None:
        msg = f"{path}: has no camera block (K, dist); run `flamectl calibrate intrinsics` first"
        raise CalibrationError(msg)
    return cal.camera, path


def _rms(a: np.ndarray) -> float:
    f = a[np.isfinite(a)]
    return float(np.sqrt(np.mean(np.square(f)))) if f.size else float("inf")


def _fmt_T(T: np.ndarray) -> str:
    from scipy.spatial.transform import Rotation

    t = T[:3, 3] * 1e3
    rpy = Rotation.from_matrix(T[:3, :3]).as_euler("xyz", degrees=True)
    return (
        f"t = [{t[0]:.1f}, {t[1]:.1f}, {t[2]:.1f}] mm, "
        f"rpy(xyz) = [{rpy[0]:.2f}, {rpy[1]:.2f}, {rpy[2]:.2f}] deg"
    )


@app.command("intrinsics")
def intrinsics(
    images: Annotated[
        list[Path], typer.Argument(help="Board images (8-bit, or 16-bit thermal PNG).")
    ],
    board: BoardOpt,
    out: Annotated[Path, typer.Option("--out", "-o", help="Calibration file to write (YAML).")],
    name: Annotated[str, typer.Option(help="Camera name recorded in the file.")] = "camera",
    fix_k3: Annotated[
        bool, typer.Option("--fix-k3", help="Hold k3 at 0 (few or low-res views).")
    ] = False,
    max_view_error: Annotated[
        float | None,
        typer.Option(
            "--max-view-error", help="Reject views above this RMS (px). Default: automatic."
        ),
    ] = None,
    no_reject: Annotated[bool, typer.Option("--no-reject", help="Keep every view.")] = False,
    subpix_win: Annotated[
        int | None, typer.Option(help="cornerSubPix half window, px. Default: from image size.")
    ] = None,
) -> None:
    """Calibrate a camera's intrinsics (K, distortion) from images of a board."""
    from flamectl.calibration.boards import parse_board_spec
    from flamectl.calibration.intrinsics import intrinsics_from_images, save_intrinsics

    b = parse_board_spec(board)
    res = intrinsics_from_images(
        images,
        b,
        name=name,
        subpix_win=subpix_win,
        reject_outliers=not no_reject,
        max_view_rms_px=max_view_error,
        fix_k3=fix_k3,
    )
    table = Table(title=f"views ({len(res.used)} of {len(res.views)} used)")
    for col in ("image", "points", "RMS px", "tilt deg", "status"):
        table.add_column(
            col, justify="right" if col in ("points", "RMS px", "tilt deg") else "left"
        )
    for v in res.views:
        table.add_row(
            Path(v.name).name,
            str(v.n_points or "-"),
            f"{v.rms_px:.3f}" if v.used else "-",
            f"{v.tilt_deg:.0f}" if v.used else "-",
            "ok" if v.used else f"[red]rejected[/red]: {v.reason}",
        )
    console.print(table)
    c = res.camera
    s = res.std_fx_fy_cx_cy
    console.print(f"RMS reprojection error: [bold]{res.rms_px:.3f} px[/bold]")
    console.print(
        f"fx = {c.fx:.2f} ± {s[0]:.2f}   fy = {c.fy:.2f} ± {s[1]:.2f}   "
        f"cx = {c.cx:.2f} ± {s[2]:.2f}   cy = {c.cy:.2f} ± {s[3]:.2f}   ({c.width}x{c.height})"
    )
    console.print(
        "K = " + np.array2string(c.K, precision=3, suppress_small=True).replace("\n", "\n    ")
    )
    console.print("dist (k1 k2 p1 p2 k3) = " + np.array2string(c.dist, precision=5))
    for w in res.warnings:
        _warn(w)
    save_intrinsics(out, res, {"command": "flamectl calibrate intrinsics"})
    console.print(f"wrote {out}")


@app.command("nozzle")
def nozzle(
    images: Annotated[
        list[Path], typer.Argument(help="Images of the nozzle board from the camera.")
    ],
    camera: CameraOpt,
    board: Annotated[
        str, typer.Option("--board", "-b", help="Nozzle board file (with T_board_nozzle).")
    ] = "nozzle",
    intrinsics_file: IntrinsicsOpt = None,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out", "-o", help="File to write T_cam_nozzle into. Default: the intrinsics file."
        ),
    ] = None,
    config: ConfigOpt = None,
) -> None:
    """Camera-to-nozzle extrinsics (T_cam_nozzle) from a board mounted on the nozzle head."""
    from flamectl.calibration.boards import parse_board_spec
    from flamectl.calibration.nozzle import nozzle_from_images, nozzle_provenance
    from flamectl.calibration.output import update_calibration
    from flamectl.io.calibfile import load_calibration

    b = parse_board_spec(board)
    cam, cam_path = _load_intrinsics(camera, intrinsics_file, config)
    res = nozzle_from_images(cam, b, images)
    table = Table(title=f"nozzle board views ({len(res.used)} of {len(res.views)} used)")
    for col in ("image", "PnP RMS px", "dev mm", "dev deg", "status"):
        table.add_column(col, justify="left" if col in ("image", "status") else "right")
    for v in res.views:
        found = np.isfinite(v.rms_px)
        table.add_row(
            Path(v.name).name,
            f"{v.rms_px:.3f}" if found else "-",
            f"{v.dev_mm:.2f}" if found else "-",
            f"{v.dev_deg:.3f}" if found else "-",
            "ok" if v.used else f"[red]rejected[/red]: {v.reason}",
        )
    console.print(table)
    console.print(f"T_{camera}_nozzle: {_fmt_T(res.T_cam_nozzle)}")
    console.print(
        f"spread over images: [bold]{res.spread_mm:.2f} mm, {res.spread_deg:.3f} deg[/bold] (RMS)"
    )
    for w in res.warnings:
        _warn(w)
    target = out or cam_path
    old = load_calibration(target) if Path(target).is_file() else None
    if old is not None and "T_ee_cam" in old.extrinsics:
        T_ee_nozzle = old.extrinsics["T_ee_cam"] @ res.T_cam_nozzle
        console.print(f"T_ee_nozzle (with this file's T_ee_cam): {_fmt_T(T_ee_nozzle)}")
    prov = nozzle_provenance(res, b)
    prov["intrinsics"] = str(cam_path)
    update_calibration(target, cam, {"T_cam_nozzle": res.T_cam_nozzle}, prov)
    console.print(f"wrote T_cam_nozzle to {target}")


@app.command("collect")
def collect(
    camera: CameraOpt,
    out: Annotated[Path, typer.Option("--out", "-o", help="Dataset folder (created or resumed).")],
    poses: Annotated[int, typer.Option("--poses", "-n", help="Number of arm poses.", min=4)] = 15,
    board: BoardOpt = "circles:4x11:0.02",
    seed: SeedOpt = None,
    config: ConfigOpt = None,
) -> None:
    """Drive the arm through diverse poses and record board images + forward kinematics."""
    from flamectl.calibration.boards import parse_board_spec
    from flamectl.calibration.collect import collect_dataset

    cfg = get_config(config)
    b = parse_board_spec(board)
    res = collect_dataset(cfg, camera, b, out, poses, seed=seed, progress=console.print)
    console.print(
        f"{res.recorded} new, {res.skipped} skipped, {res.total} poses in {out} "
        f"({res.resumed} already there)"
    )
    for w in res.warnings:
        _warn(w)


@app.command("hand-eye")
def hand_eye(
    dataset: Annotated[Path, typer.Argument(help="Dataset folder from `calibrate collect`.")],
    mode: Annotated[
        str | None,
        typer.Option(
            "--mode",
            help="eye-in-hand (camera on the flange) or eye-to-hand. Default: the dataset's.",
        ),
    ] = None,
    intrinsics_file: IntrinsicsOpt = None,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out", "-o", help="File to write the result into. Default: the intrinsics file."
        ),
    ] = None,
    drop_outliers: Annotated[
        bool, typer.Option("--drop-outliers", help="Re-run without the flagged poses.")
    ] = False,
    allow_degenerate: Annotated[
        bool, typer.Option("--allow-degenerate", help="Calibrate even a degenerate pose set.")
    ] = False,
    config: ConfigOpt = None,
) -> None:
    """Hand-eye calibration with every OpenCV method, scored by leave-one-out prediction."""
    from flamectl.calibration.dataset import HandEyeDataset, dataset_samples
    from flamectl.calibration.handeye import calibrate_hand_eye
    from flamectl.calibration.output import update_calibration
    from flamectl.io.calibfile import load_calibration

    ds = HandEyeDataset.open(dataset, warn=_warn)
    if intrinsics_file is not None or ds.intrinsics is None:
        cam, cam_path = _load_intrinsics(ds.camera_name, intrinsics_file, config)
        intr_src = str(cam_path)
    else:
        cam, intr_src = ds.intrinsics, f"{dataset}/dataset.yaml"
        cam_path = None
    m = mode or ds.mode
    samples, skipped = dataset_samples(ds, cam)
    for sid, why in skipped:
        _warn(f"pose {sid} skipped: {why}")
    res = calibrate_hand_eye(samples, cam, m, allow_degenerate=allow_degenerate)
    if drop_outliers and res.outliers:
        bad = {n for n, _ in res.outliers}
        console.print(f"dropping {len(bad)} outlier pose(s): {', '.join(sorted(bad))}")
        samples = [s for s in samples if s.name not in bad]
        res = calibrate_hand_eye(samples, cam, m, allow_degenerate=allow_degenerate)
    d = res.diversity
    console.print(
        f"{len(samples)} poses; largest rotation {d.max_rotation_deg:.0f} deg, spread about principal "
        f"axes {d.axis_spread_deg[0]:.1f} / {d.axis_spread_deg[1]:.1f} / {d.axis_spread_deg[2]:.1f} deg"
    )
    table = Table(title=f"hand-eye methods ({m}); score = RMS leave-one-out reprojection")
    for col in ("method", "LOO px", "LOO mm", "LOO deg", "resid mm", "resid deg", ""):
        table.add_column(col, justify="left" if col in ("method", "") else "right")
    for r in sorted(res.methods, key=lambda r: r.score):
        if not r.ok:
            table.add_row(r.name, "-", "-", "-", "-", "-", f"[red]failed[/red]: {r.error[:60]}")
            continue
        table.add_row(
            r.name,
            f"{r.score:.3f}",
            f"{float(np.median(r.loo_trans_mm)):.2f}",
            f"{float(np.median(r.loo_rot_deg)):.3f}",
            f"{_rms(r.trans_res_mm):.2f}",
            f"{_rms(r.rot_res_deg):.3f}",
            "[bold green]best[/bold green]" if r is res.best else "",
        )
    console.print(table)
    for n, why in res.outliers:
        _warn(f"outlier pose {n}: {why}")
    for w in res.warnings:
        _warn(w)
    assert res.best.X is not None and res.best.Y is not None
    console.print(f"{res.x_name}: {_fmt_T(res.best.X)}")
    console.print(f"{res.y_name}: {_fmt_T(res.best.Y)}")
    extr: dict[str, np.ndarray] = {res.x_name: res.best.X}
    if m == "eye-to-hand":
        try:
            cfg = get_config(config)
            arm = load_calibration(cfg.arm.calibration)
            if "T_body_arm" in arm.extrinsics:
                extr["T_body_cam"] = arm.extrinsics["T_body_arm"] @ res.best.X
        except Exception as err:
            _warn(f"T_body_cam not written (no arm calibration with T_body_arm: {err})")
    target = out or cam_path
    if target is None:
        try:
            target = _camera_file(ds.camera_name, config)
        except Exception:
            target = Path(dataset) / "handeye.yaml"
    best = res.best
    prov: dict[str, Any] = {
        "method": f"opencv hand-eye, best of {len(res.methods)} by leave-one-out: {best.name}",
        "mode": m,
        "inputs": {"dataset": str(dataset), "intrinsics": intr_src, "poses": res.sample_names},
        "residuals": {
            r.name: {
                "loo_px_rms": r.score,
                "loo_mm_median": float(np.median(r.loo_trans_mm)),
                "loo_deg_median": float(np.median(r.loo_rot_deg)),
            }
            for r in res.methods
            if r.ok
        },
        "per_pose": {
            n: {
                "loo_px": float(best.loo_px[i]),
                "resid_mm": float(best.trans_res_mm[i]),
                "resid_deg": float(best.rot_res_deg[i]),
            }
            for i, n in enumerate(res.sample_names)
        },
        res.y_name: best.Y,
        "outliers": dict(res.outliers),
        "skipped": dict(skipped),
        "warnings": list(res.warnings),
    }
    update_calibration(target, None if Path(target).is_file() else cam, extr, prov)
    console.print(f"wrote {', '.join(extr)} to {target}")


@app.command("export")
def export(
    calib: Annotated[Path, typer.Argument(help="flamectl calibration file (calib/*.yaml).")],
    to: Annotated[
        str,
        typer.Option(
            "--to",
            help="ros (camera_info YAML), opencv (FileStorage YAML) or kalibr (camchain.yaml).",
        ),
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="File to write.")],
) -> None:
    """Write a calibration file's intrinsics for ROS, OpenCV or Kalibr."""
    from flamectl.io.atomic import atomic_write_text
    from flamectl.io.calib_formats import export_text
    from flamectl.io.calibfile import load_calibration

    cal = load_calibration(calib, calib.stem)
    if cal.camera is None:
        msg = f"{calib}: has no camera block (K, dist) to export"
        raise CalibrationError(msg)
    atomic_write_text(out, export_text(cal.camera, to))
    console.print(f"wrote {out} ({to})")


@app.command("import")
def import_(
    file: Annotated[
        Path, typer.Argument(help="ROS camera_info, OpenCV FileStorage or Kalibr camchain YAML.")
    ],
    out: Annotated[
        Path,
        typer.Option(
            "--out", "-o", help="flamectl calibration file to write (its extrinsics are kept)."
        ),
    ],
    from_: Annotated[
        str | None,
        typer.Option("--from", help="ros, opencv or kalibr. Default: recognised from the file."),
    ] = None,
    camera: Annotated[
        str | None,
        typer.Option("--camera", help="Camera key of a camchain with several (cam0, cam1...)."),
    ] = None,
) -> None:
    """Read intrinsics from a ROS, OpenCV or Kalibr calibration file into a flamectl calibration file."""
    from flamectl.calibration.output import update_calibration
    from flamectl.io.calib_formats import FORMATS, import_text

    if from_ is not None and from_ not in FORMATS:
        msg = f"--from: expected one of {', '.join(FORMATS)}, got {from_!r}"
        raise CalibrationError(msg)
    try:
        text = file.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        msg = f"{file}: cannot be read ({getattr(err, 'strerror', None) or err})"
        raise CalibrationError(msg) from err
    fmt, cam = import_text(text, str(file), from_, camera)
    update_calibration(
        out, cam, {}, {"method": f"imported from {fmt}", "inputs": {"file": str(file)}}
    )
    console.print(f"wrote {out} (from {fmt}: {cam.width}x{cam.height}, fx = {cam.fx:.3f})")
