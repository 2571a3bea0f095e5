"""`flamectl capture`: record synchronised thermal pairs into a ``flamectl-capture/1`` session.

Each frame gets ``T_cam_nozzle`` from the *believed* calibration chain and the arm's forward
kinematics (what the real robot knows) and ``gravity_nozzle`` from the base pose. With ``--torch``
the flame burns during the capture under :class:`flamectl.safety.controller.TorchController` (the
only code that opens the gas): interlocks at the capture pose, supervised burns of at most
``safety.max_burn_s`` each (re-armed and re-lit as often as the capture needs), the gas closed in
every exit path. The session is written crash-safely (each frame line after its images): Ctrl-C
leaves a readable session of the frames so far.
"""

from __future__ import annotations

import datetime as _dt
import math
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import numpy as np
import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from flamectl.cli.common import ConfigOpt, SeedOpt, console, err_console, get_config, quiet
from flamectl.config.schema import Config
from flamectl.errors import HardwareError, SafetyError

if TYPE_CHECKING:  # the devices and the session format (OpenCV) load when recording, not for --help
    from flamectl.hardware.interfaces import Robot, ThermalFrame
    from flamectl.io.capture import SessionWriter

DEFAULT_FRAMES = 20
DEFAULT_THRESHOLD_K = 373.15
TORCH_WARMUP_S = 2.0
"""Seconds of burning before recording starts (the burner head and the flame settle)."""


def _capture_q(robot: Robot) -> np.ndarray:
    from flamectl.hardware.kinematics import z1
    from flamectl.hardware.sim import mounts  # the robot's design (pure; no simulator state)

    q = mounts.capture_pose_q()
    if not z1.within_limits(q):
        msg = "the capture pose is outside the arm's joint limits"
        raise HardwareError(msg)
    return q


class _Recorder:
    """Turns thermal frame pairs into session frames."""

    def __init__(
        self,
        robot: Robot,
        writer: SessionWriter,
        config: Config,
        limit: int | None,
        threshold_K: float,
    ) -> None:
        self.robot = robot
        self.writer = writer
        self.limit = limit
        self.threshold_K = threshold_K
        self.count = 0
        self.labels: dict[str, Any] = {}
        if config.uses_simulator():
            self.labels["wind"] = config.sim.wind
        self.on_frame: Any = None
        self.burn: str | None = None
        """``labels.burn`` of the frames recorded now (each lighting of the torch is one burn,
        what ``flame-fit --fuse`` fits jointly), None while the torch is off."""

    @property
    def done(self) -> bool:
        return self.limit is not None and self.count >= self.limit

    def record(self, frames: dict[str, ThermalFrame], torch_on: bool) -> None:
        from flamectl.hardware.kinematics import chain

        if self.done or not {"cam0", "cam1"} <= set(frames):
            return
        robot = self.robot
        q = robot.arm.joint_positions()
        poses = chain.T_cam_nozzle(robot.extrinsics, q)
        gravity = chain.gravity_nozzle(robot.extrinsics, q, robot.base.T_odom_body())
        extra: dict[str, Any] = {
            "t_cam": {n: round(float(f.t), 6) for n, f in frames.items()},
            "seq": {n: int(f.seq) for n, f in frames.items()},
            "joints_rad": np.round(q, 6).tolist(),
        }
        ffc = [n for n, f in frames.items() if f.ffc_in_progress]
        if ffc:
            extra["ffc_in_progress"] = ffc
        world = robot.sim
        if world is not None:  # ground truth, for scoring fits (readers ignore unknown keys)
            truth = world.truth.flame(self.threshold_K)
            extra["sim_truth"] = (
                None
                if truth is None
                else {
                    "frame": "nozzle",
                    "center": np.round(truth.center, 5).tolist(),
                    "radius": np.round(truth.radius, 5).tolist(),
                    "wind_mps": np.round(world.truth.wind(), 3).tolist(),
                }
            )
        labels = dict(self.labels, torch=bool(torch_on))
        if torch_on and self.burn is not None:
            labels["burn"] = self.burn
        self.writer.add(
            {n: frames[n].temp_K for n in ("cam0", "cam1")},
            poses,
            t=float(frames["cam0"].t),
            gravity_nozzle=gravity,
            labels=labels,
            extra=extra,
            T_odom_body=robot.base.T_odom_body(),
            T_body_nozzle=chain.T_body_nozzle(robot.extrinsics, q),
        )
        self.count += 1
        if self.on_frame is not None:
            self.on_frame()


def _read_pair(robot: Robot, config: Config) -> dict[str, ThermalFrame]:
    return {
        n: robot.thermal[n].read(getattr(config.cameras, n).frame_timeout_s)
        for n in ("cam0", "cam1")
    }


def _wait_out_ffc(robot: Robot, config: Config) -> None:
    """Stream both cameras until neither reports a flat-field correction, before arming.

    A Lepton runs an FFC at power-up (the simulator's for 0.4 s after opening), and an FFC shows
    only on a frame that follows another: the stream freezes (the real backend flags frames
    identical for ``ffc_stall_s``, :mod:`flamectl.hardware.real.lepton`), so the very first frame
    cannot say. The mission and a capture at the capture pose arm after an arm move that outlasts
    it; ``--stay`` armed inside it, and the controller's ``ffc_stall`` check (rightly: a frozen
    image cannot supervise a flame) refused. So watch the streams for at least the longest
    ``ffc_stall_s``, then until a pair is out of FFC, at most ``safety.ffc_wait_s``; the
    interlock is untouched: an FFC that does not end still refuses at arming."""
    clock = robot.clock
    watch_s = max(getattr(config.cameras, n).ffc_stall_s for n in ("cam0", "cam1"))
    t0 = clock.now()
    while True:
        frames = _read_pair(robot, config)
        elapsed = clock.now() - t0
        if elapsed >= watch_s and not any(f.ffc_in_progress for f in frames.values()):
            return
        if elapsed > watch_s + config.safety.ffc_wait_s:
            return  # the controller refuses to arm (ffc_stall) and says why


def _capture_cold(robot: Robot, config: Config, rec: _Recorder, seconds: float | None) -> None:
    t0 = robot.clock.now()
    while not rec.done:
        if seconds is not None and robot.clock.now() - t0 >= seconds:
            return
        rec.record(_read_pair(robot, config), torch_on=False)


def _capture_burning(
    robot: Robot,
    config: Config,
    rec: _Recorder,
    seconds: float | None,
    session: Path,
    q: np.ndarray,
    stay: bool,
) -> None:
    from flamectl.hardware.kinematics import z1
    from flamectl.io.events import EventLog
    from flamectl.safety.controller import TorchController, install_signal_handlers

    events = EventLog(session / "events.jsonl", robot.clock.now)
    fps = config.sim.thermal_fps if config.uses_simulator() else 8.7
    max_burn = config.safety.max_burn_s
    T_cmd = z1.forward_kinematics(q)
    t_rec = 0.0  # seconds of recording so far
    n_burns = 0
    stamp = f"{_dt.datetime.now():%Y%m%dT%H%M%S}"
    _wait_out_ffc(robot, config)
    with TorchController.from_config(robot, config, events) as tc, install_signal_handlers(tc):
        while not rec.done and (seconds is None or t_rec < seconds):
            # how long this burn must be: warm-up, then the frames still needed (capped)
            want = (
                (rec.limit - rec.count) / fps + 0.35
                if rec.limit is not None
                else (seconds or 0.0) - t_rec
            )
            burn_s = min(max_burn, TORCH_WARMUP_S + max(want, 0.2))
            # unique across captures appended to one session (their clocks may restart)
            rec.burn = f"burn-{stamp}-{n_burns}"
            n_burns += 1
            try:
                tc.arm(T_cmd)
            except SafetyError as err:
                if not stay:
                    raise
                msg = f"{err} (--stay: at the arm's current pose; without it the capture moves to the capture pose first)"
                raise SafetyError(msg) from err
            start = [math.nan]

            def on_frames(frames: dict[str, ThermalFrame], start: list[float] = start) -> None:
                now = robot.clock.now()
                if math.isnan(start[0]):
                    start[0] = now
                if now - start[0] >= TORCH_WARMUP_S:
                    rec.record(frames, torch_on=True)

            t_before = robot.clock.now()
            tc.burn(burn_s, on_frames=on_frames)
            t_rec += max(robot.clock.now() - t_before - TORCH_WARMUP_S, 0.0)


def capture(
    frames: Annotated[
        int | None,
        typer.Option(
            "--frames", "-n", min=1, help=f"Number of frame pairs (default {DEFAULT_FRAMES})."
        ),
    ] = None,
    seconds: Annotated[
        float | None,
        typer.Option("--seconds", "-s", min=0.1, help="Record for this many seconds instead."),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option("--out", "-o", help="Session folder (default: capture-YYYYmmdd-HHMMSS)."),
    ] = None,
    torch: Annotated[
        bool,
        typer.Option(
            "--torch/--no-torch", help="Light the torch (safety-controlled) while capturing."
        ),
    ] = False,
    stay: Annotated[
        bool,
        typer.Option(
            "--stay", help="Capture at the arm's current pose (do not move to the capture pose)."
        ),
    ] = False,
    config: ConfigOpt = None,
    seed: SeedOpt = None,
) -> None:
    """Record synchronised thermal pairs (cam0, cam1) with their nozzle poses into a capture session.

    The arm first moves to the capture pose (unless --stay). With --torch the flame burns during
    the capture (ignition, supervision and shutdown by the torch safety controller). Ctrl-C stops
    the capture and leaves a readable session.
    """
    if frames is not None and seconds is not None:
        raise typer.BadParameter("give --frames or --seconds, not both")
    limit = frames if frames is not None else (None if seconds is not None else DEFAULT_FRAMES)
    cfg = get_config(config)
    session = out or Path(f"capture-{_dt.datetime.now():%Y%m%d-%H%M%S}")
    if (session / "frames.jsonl").exists():
        err_console.print(f"note: {session} exists; appending to it", highlight=False)

    from flamectl.hardware.registry import open_robot
    from flamectl.io.capture import SessionWriter

    robot = open_robot(cfg, seed=seed)
    interrupted = False
    writer: SessionWriter | None = None
    rec: _Recorder | None = None
    try:
        q = robot.arm.joint_positions() if stay else _capture_q(robot)
        if not stay:
            robot.arm.move_joints(q, cfg.arm.move_timeout_s)
        meta = {
            "source": "flamectl capture",
            "config": str(cfg.source) if cfg.source else None,
            "simulated": cfg.uses_simulator(),
            "seed": (cfg.sim.seed if seed is None else seed) if cfg.uses_simulator() else None,
            "torch": torch,
        }
        cams = {n: robot.thermal[n].intrinsics for n in ("cam0", "cam1")}
        threshold = cfg.flame_fit.threshold_K or DEFAULT_THRESHOLD_K
        writer = SessionWriter(
            session, cams, threshold, cfg.cameras.recording_scale_K, extra_meta=meta
        )
        rec = _Recorder(robot, writer, cfg, limit, threshold)
        columns = [
            TextColumn("[bold]capture"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
        ]
        total = limit if limit is not None else None
        with Progress(*columns, console=err_console, disable=quiet(), transient=False) as progress:
            task = progress.add_task("capture", total=total)
            rec.on_frame = lambda: progress.update(task, advance=1)
            if torch:
                _capture_burning(robot, cfg, rec, seconds, session, q, stay)
            else:
                _capture_cold(robot, cfg, rec, seconds)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if writer is not None:
            writer.close()
        robot.close()  # gas first, then every device
    n = rec.count if rec is not None else 0
    if interrupted:
        err_console.print(f"interrupted: {n} frame(s) in {session} (readable)", highlight=False)
        raise typer.Exit(130)
    if not quiet():
        console.print(f"{n} frame(s) written to {session}", highlight=False)
