"""flamectl's Spot backend over real gRPC/TLS: the unmodified bosdyn-client against the emulator.

One emulator (in-process threads, 127.0.0.1, a fresh test CA) serves the whole module; each test
leaves the robot as it found it (sitting, motors off, lease returned, faults cleared).
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml

pytest.importorskip("bosdyn.client", reason="bosdyn-client (extra 'spot') not installed")
pytest.importorskip("cryptography", reason="cryptography (extra 'spot') not installed")

from bosdyn.api import robot_state_pb2

from flamectl.config.schema import BaseConfig
from flamectl.errors import HardwareError, SafetyError
from flamectl.hardware.emulators.spot import Obstacle, SpotEmulator
from flamectl.hardware.interfaces import Pose2D
from flamectl.hardware.real import spot

pytestmark = [
    pytest.mark.timeout(90),
    pytest.mark.filterwarnings("ignore:read_binary is deprecated:DeprecationWarning"),
]

REPO = Path(__file__).resolve().parents[3]
SKEW_S = 1.5  # the emulated robot's clock runs 1.5 s ahead of ours
#: a disc the robot cannot enter, 2 m along -y
OBSTACLE = Obstacle(0.0, -2.0, 0.5)
ON = robot_state_pb2.PowerState.MOTOR_POWER_STATE_ON


@pytest.fixture(scope="module")
def emu(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SpotEmulator]:
    folder = tmp_path_factory.mktemp("spot-emu")
    with SpotEmulator(folder, 0, obstacles=[OBSTACLE], clock_skew_s=SKEW_S) as e:
        yield e


@pytest.fixture(autouse=True)
def _clean_env(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(spot.ENV_USERNAME, raising=False)
    monkeypatch.delenv(spot.ENV_PASSWORD, raising=False)


@pytest.fixture(autouse=True)
def _robot_restored(emu: SpotEmulator) -> Iterator[None]:
    yield
    emu.lose_comms(False)
    emu.power_fault(False)
    emu.press_estop(False)
    with emu.model.lock:
        emu.model.lease_owner = ""
        emu.model.x = emu.model.y = emu.model.yaw = 0.0
        emu.model.standing = False
        emu.model.motor = robot_state_pb2.PowerState.STATE_OFF


def _section(emu: SpotEmulator, **kw: object) -> BaseConfig:
    fields: dict[str, object] = {
        "backend": "spot",
        "hostname": "127.0.0.1",
        "port": emu.port,
        "certificate": emu.ca_path,
        "credentials_file": emu.credentials_path,
        "connect_timeout_s": 3.0,
        "rpc_timeout_s": 1.0,
        "max_speed_mps": 1.0,
        "lease_interval_s": 0.2,
    }
    fields.update(kw)
    return BaseConfig(**fields)


def _config_file(folder: Path, emu: SpotEmulator, **sim: object) -> Path:
    """A config: the Spot backend at the emulator, the simulator (design calibration) for the rest."""
    from flamectl.config import DEFAULT_CONFIG
    from flamectl.hardware.sim import mounts

    mounts.write_calibration_files(folder / "calib")
    data = yaml.safe_load(DEFAULT_CONFIG.read_text())
    for cam in ("cam0", "cam1", "rgbd"):
        data["cameras"][cam]["calibration"] = str(folder / "calib" / f"{cam}.yaml")
    data["arm"]["calibration"] = str(folder / "calib" / "arm.yaml")
    base = _section(emu).model_dump(mode="json", exclude_defaults=True)
    data["base"] = base
    data.setdefault("sim", {}).update(sim)
    path = folder / "config.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


# -- connect, time sync, lease -------------------------------------------------------------------


def test_connect_syncs_time_takes_and_returns_the_lease(emu: SpotEmulator) -> None:
    base = spot.open_base(_section(emu), None)
    try:
        with emu.model.lock:
            assert emu.model.lease_owner.startswith("flamectl")
            seq = emu.model.lease_seq
        converter = base.c.robot.time_sync.get_robot_time_converter()
        t = time.time()
        robot_t = converter.robot_timestamp_from_local_secs(t)
        assert robot_t.seconds + robot_t.nanos * 1e-9 == pytest.approx(t + SKEW_S, abs=0.01)
        h = base.health()
        assert h.lease_ok and not h.estop_engaged and not h.moving
        assert h.estop_keepalive_age_s < 0.5
        assert not base.motor_power_on()  # opening never powers the motors
        from bosdyn.client.lease import LeaseKeepAlive

        assert type(base.c.lease_keepalive) is LeaseKeepAlive  # the SDK's own, no private overrides
    finally:
        base.close()
    with emu.model.lock:
        assert emu.model.lease_owner == ""  # returned
        assert emu.model.lease_seq == seq


def test_read_only_open_takes_nothing(emu: SpotEmulator) -> None:
    before = emu.estop_config().SerializeToString()
    base = spot.open_base(_section(emu, read_only=True), None)
    try:
        with emu.model.lock:
            assert emu.model.lease_owner == ""
        assert base.read_only and not base.health().lease_ok
        assert base.pose().frame == "odom"
        with pytest.raises(HardwareError, match="read-only"):
            base.stand()
    finally:
        base.close()
    assert emu.estop_config().SerializeToString() == before


# -- power, stand, walk -------------------------------------------------------------------------


def test_power_on_walk_to_a_goal_arrive_and_power_off(emu: SpotEmulator) -> None:
    base = spot.open_base(_section(emu, max_speed_mps=1.0), None)
    try:
        base.stand()
        assert base.motor_power_on()
        t0 = time.monotonic()
        base.walk_to(Pose2D(0.8, 0.3, 0.4, "odom"), timeout_s=10)
        took = time.monotonic() - t0
        p = base.pose()
        assert math.hypot(p.x - 0.8, p.y - 0.3) < base.arrival.position_m
        assert abs(p.yaw - 0.4) < base.arrival.yaw_rad
        assert took >= math.hypot(0.8, 0.3) / 1.0 - 0.05  # bounded speed: no teleporting
        assert not base.health().moving
        # a body-frame goal: 0.5 m ahead of where it now faces
        base.walk_to(Pose2D(0.5, 0.0, 0.0, "body"), timeout_s=10)
        q = base.pose()
        assert q.x == pytest.approx(p.x + 0.5 * math.cos(p.yaw), abs=0.1)
        assert q.y == pytest.approx(p.y + 0.5 * math.sin(p.yaw), abs=0.1)
    finally:
        base.close()
    with emu.model.lock:
        assert emu.model.motor == robot_state_pb2.PowerState.STATE_OFF  # we powered on: off again
        assert not emu.model.standing


def test_a_blocked_goal_is_reported_not_arrived(emu: SpotEmulator) -> None:
    base = spot.open_base(_section(emu), None)
    try:
        base.stand()
        with pytest.raises(HardwareError, match="blocked") as exc:
            base.walk_to(Pose2D(0.0, -2.0, 0.0, "odom"), timeout_s=10)
        assert "\n" not in str(exc.value)
        p = base.pose()
        assert OBSTACLE.r - 0.05 < math.hypot(p.x - OBSTACLE.x, p.y - OBSTACLE.y) < OBSTACLE.r + 0.1
    finally:
        base.close()


def test_power_fault_is_a_clear_error(emu: SpotEmulator) -> None:
    base = spot.open_base(_section(emu), None)
    try:
        emu.power_fault()
        with pytest.raises(HardwareError, match=r"powering on failed: \w*Fault") as exc:
            base.stand()
        assert "\n" not in str(exc.value)
    finally:
        base.close()


# -- E-stop ------------------------------------------------------------------------------------


def test_estop_configuration_unchanged_by_connect_and_close(emu: SpotEmulator) -> None:
    before = emu.estop_config().SerializeToString()
    for mode in ("operator", "own"):
        base = spot.open_base(_section(emu, estop=mode), None)
        try:
            base.stand()
            if mode == "own":
                names = [e.name for e in emu.estop_config().endpoints]
                assert names == ["tablet", "flamectl"]  # added beside the operator's, not instead
                ours = emu.estop_config().endpoints[1]
                assert ours.timeout.seconds + ours.timeout.nanos * 1e-9 == 5.0  # vendor default
                assert base.health().estop_keepalive_age_s < 1.0
        finally:
            base.close()
        assert emu.estop_config().SerializeToString() == before, mode


def test_an_operator_estop_is_required_and_must_be_released(
    emu: SpotEmulator, tmp_path: Path
) -> None:
    emu.press_estop()
    with pytest.raises(HardwareError, match=r"E-stop is engaged \(ESTOP_LEVEL_CUT by tablet\)"):
        spot.open_base(_section(emu), None)
    with emu.model.lock:
        assert emu.model.lease_owner == ""  # nothing taken on the way
    emu.press_estop(False)
    with SpotEmulator(tmp_path, 0, operator_estop=False) as bare:
        before = bare.estop_config().SerializeToString()
        with pytest.raises(HardwareError, match="no operator E-stop is configured"):
            spot.open_base(_section(bare), None)
        assert bare.estop_config().SerializeToString() == before
        base = spot.open_base(_section(bare, estop="own"), None)  # flamectl's own endpoint
        try:
            base.stand()
            assert base.motor_power_on()
        finally:
            base.close()


def test_comms_loss_is_one_clear_line(emu: SpotEmulator) -> None:
    base = spot.open_base(_section(emu), None)
    try:
        emu.lose_comms()
        t0 = time.monotonic()
        with pytest.raises(HardwareError, match="no answer while reading the robot state") as exc:
            base.health()
        assert time.monotonic() - t0 < 3.0
        assert "\n" not in str(exc.value)
        with pytest.raises(HardwareError, match=r"did not answer in time") as exc:
            spot.open_base(_section(emu), None)
        assert "\n" not in str(exc.value)
        emu.lose_comms(False)
        assert base.health().lease_ok
    finally:
        emu.lose_comms(False)
        base.close()


# -- burns with the Spot base: the gas closes first ----------------------------------------------


def _burn_with_fault(emu: SpotEmulator, folder: Path, fault: str):
    from flamectl.config import load_config
    from flamectl.hardware.registry import open_robot
    from flamectl.hardware.sim import mounts
    from flamectl.io.events import EventLog
    from flamectl.safety import TorchController

    cfg = load_config(_config_file(folder, emu, realtime=True))
    estop_before = emu.estop_config().SerializeToString()
    robot = open_robot(cfg, seed=2)  # the simulator's igniter lights at once with seed 2
    inject = {"lease-loss": emu.take_lease, "estop": emu.press_estop, "comms-loss": emu.lose_comms}[
        fault
    ]
    injected: list[float] = []
    try:
        robot.arm.move_joints(mounts.capture_pose_q())
        T = robot.arm.forward_kinematics()
        events = EventLog(None, robot.clock.now)
        with TorchController.from_config(robot, cfg, events) as c:
            c.arm(T)
            timer = threading.Timer(1.5, lambda: (injected.append(time.monotonic()), inject()))
            timer.start()
            try:
                with pytest.raises(SafetyError) as exc:
                    c.burn(6.0)
            finally:
                timer.cancel()
            t_closed = time.monotonic()
            assert not robot.torch.gas_is_open()
        return events, str(exc.value), injected[0], t_closed
    finally:
        emu.lose_comms(False)  # the network is back before the devices are closed
        robot.close()
        assert emu.estop_config().SerializeToString() == estop_before  # a whole trial's open/close


@pytest.mark.parametrize(
    ("fault", "trip", "limit_s"),
    [
        ("lease-loss", "lease", 1.5),
        ("estop", "estop", 1.5),
        # an unanswered robot-state read is seen after base.rpc_timeout_s (1 s here)
        ("comms-loss", "base_unreachable", 2.5),
    ],
)
def test_lease_loss_estop_or_comms_loss_during_a_burn_closes_the_gas(
    emu: SpotEmulator, tmp_path: Path, fault: str, trip: str, limit_s: float
) -> None:
    events, err, t_fault, t_closed = _burn_with_fault(emu, tmp_path, fault)
    assert trip in err
    names = [r["event"] for r in events.records]
    assert "flame_confirmed" in names
    closed = events.of("gas_closed")[-1]
    assert closed["trip"] == trip
    assert names.index("interlock") < names.index("gas_closed")  # the trip's first act
    # the gas closes on the next interlock check after the robot reports it (lease: within one
    # RetainLease period, 0.2 s here); generous wall-time margin for a loaded 2-core machine
    assert t_closed - t_fault < limit_s
    print(f"{fault}: gas closed {t_closed - t_fault:.2f} s (wall) after the fault")


# -- hw check ------------------------------------------------------------------------------------


def _hw_check(cfg: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("BOSDYN_CLIENT_")}
    env["COLUMNS"] = "400"
    return subprocess.run(
        [sys.executable, "-m", "flamectl", "hw", "check", "--config", str(cfg), *extra],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=REPO,
        env=env,
    )


def _row(out: str, device: str) -> str:
    return next(line for line in out.splitlines() if line.strip("│ ").startswith(device))


def test_hw_check_shows_base_ok_read_only_and_full_probes_stand_and_sit(
    emu: SpotEmulator, tmp_path: Path
) -> None:
    cfg = _config_file(tmp_path, emu)
    before = emu.estop_config().SerializeToString()
    with emu.model.lock:
        seq_before = emu.model.lease_seq
    proc = _hw_check(cfg)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out
    row = _row(out, "base")
    assert "spot" in row and " ok " in row and "read-only" in row, row
    with emu.model.lock:
        assert emu.model.lease_seq == seq_before  # no lease taken
        assert emu.model.motor == robot_state_pb2.PowerState.STATE_OFF
    assert emu.estop_config().SerializeToString() == before
    proc = _hw_check(cfg, "--full")
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out
    row = _row(out, "base")
    assert " ok " in row and "lease ok" in row and "stand + sit ok" in row, row
    with emu.model.lock:
        assert emu.model.lease_owner == ""  # returned
        assert emu.model.motor == robot_state_pb2.PowerState.STATE_OFF
        whats = [what for _, what in emu.model.events]
    assert "motors on" in whats and "safe power off: motors off" in whats
    assert emu.estop_config().SerializeToString() == before  # the operator's E-stop untouched


# -- the CLI -------------------------------------------------------------------------------------


def test_flamectl_emulate_spot_serves_until_sigterm(tmp_path: Path) -> None:
    import signal

    folder = tmp_path / "emu"
    proc = subprocess.Popen(
        [
            *(sys.executable, "-m", "flamectl", "emulate", "spot", "--port", "0"),
            *("--dir", str(folder), "--inject", "estop@2"),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=REPO,
        env={**os.environ, "COLUMNS": "400"},
    )
    try:
        line = proc.stdout.readline()
        assert "Spot emulator on 127.0.0.1:" in line, line + proc.stderr.read()
        port = int(line.split("127.0.0.1:")[1].split()[0])
        section = BaseConfig(
            backend="spot",
            hostname="127.0.0.1",
            port=port,
            certificate=folder / "ca.pem",
            credentials_file=folder / "credentials",
            read_only=True,
        )
        assert (folder / "credentials").stat().st_mode & 0o077 == 0  # owner-only
        base = spot.open_base(section, None)
        try:
            deadline = time.monotonic() + 10.0
            while not base.health().estop_engaged and time.monotonic() < deadline:
                time.sleep(0.1)
            assert base.health().estop_engaged  # --inject estop@2: the operator pressed it
        finally:
            base.close()
    finally:
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    assert "stopped" in out


def test_emulate_spot_bad_options_are_one_line() -> None:
    from flamectl.errors import ConfigError

    for args, needle in (
        (["--inject", "meteor@1"], "unknown fault"),
        (["--obstacle", "1,2"], "expected X,Y,R"),
    ):
        proc = subprocess.run(
            [sys.executable, "-m", "flamectl", "emulate", "spot", "--port", "0", *args],
            capture_output=True,
            text=True,
            timeout=30,
            cwd=REPO,
        )
        assert proc.returncode == ConfigError.exit_code, proc.stderr  # 3 (2 is usage)
        assert needle in proc.stderr and "Traceback" not in proc.stderr


def test_attaching_to_a_standing_robot_leaves_it_standing(emu: SpotEmulator) -> None:
    """Powered and standing (by the tablet): flamectl attaches, commands, and leaves it so."""
    with emu.model.lock:
        emu.model.motor, emu.model.standing = ON, True
    before = emu.estop_config().SerializeToString()
    base = spot.open_base(_section(emu), None)
    try:
        base.stand()  # already powered: no power-on of ours
        base.walk_to(Pose2D(0.3, 0.0, 0.0, "odom"), timeout_s=10)
    finally:
        base.close()
    with emu.model.lock:
        assert emu.model.motor == ON and emu.model.lease_owner == ""
    assert emu.estop_config().SerializeToString() == before


def test_own_estop_on_a_powered_robot_settles_then_cuts_before_leaving(emu: SpotEmulator) -> None:
    with emu.model.lock:
        emu.model.motor, emu.model.standing = ON, True
    before = emu.estop_config().SerializeToString()
    base = spot.open_base(_section(emu, estop="own"), None)
    base.close()
    with emu.model.lock:
        assert emu.model.motor == robot_state_pb2.PowerState.STATE_OFF  # sat and cut, not dropped
    assert emu.estop_config().SerializeToString() == before  # and our endpoint is gone
