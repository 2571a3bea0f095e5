"""Robot credentials (environment or an owner-only file), redaction, and ``flamectl torch``."""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path

import pytest
from typer.testing import CliRunner

from flamectl.cli.main import app
from flamectl.config.credentials import (
    REDACTED,
    CredentialsError,
    RedactingFilter,
    Secret,
    load_spot_credentials,
    redact,
    register_secret,
)
from flamectl.errors import ConfigError
from flamectl.safety.lockout import LockoutStore

runner = CliRunner()


def _creds_file(
    tmp_path: Path, mode: int, text: str = "username: admin\npassword: hunter2-xyz\n"
) -> Path:
    p = tmp_path / "spot-creds"
    p.write_text(text)
    p.chmod(mode)
    return p


def test_from_the_environment_first(tmp_path: Path) -> None:
    env = {"BOSDYN_CLIENT_USERNAME": "op", "BOSDYN_CLIENT_PASSWORD": "s3cret-env"}
    c = load_spot_credentials(_creds_file(tmp_path, 0o600), env)
    assert (c.username, c.password.reveal(), c.source) == ("op", "s3cret-env", "environment")


def test_owner_only_file(tmp_path: Path) -> None:
    c = load_spot_credentials(_creds_file(tmp_path, 0o600), {})
    assert c.username == "admin"
    assert c.password.reveal() == "hunter2-xyz"
    assert "hunter2" not in repr(c)
    assert "hunter2" not in f"{c.password} {c}"


@pytest.mark.parametrize("mode", [0o644, 0o640, 0o604, 0o660, 0o666])
def test_group_or_world_readable_file_refused(tmp_path: Path, mode: int) -> None:
    with pytest.raises(CredentialsError, match=r"chmod 600") as ei:
        load_spot_credentials(_creds_file(tmp_path, mode), {})
    assert "hunter2" not in str(ei.value)
    assert isinstance(ei.value, ConfigError)


@pytest.mark.parametrize(
    ("text", "needle"),
    [("username: admin\n", "needs"), ("", "needs"), ("password = x y z\n", "needs")],
)
def test_malformed_file(tmp_path: Path, text: str, needle: str) -> None:
    with pytest.raises(CredentialsError, match=needle):
        load_spot_credentials(_creds_file(tmp_path, 0o600, text), {})


def test_missing_everything(tmp_path: Path) -> None:
    with pytest.raises(CredentialsError, match="BOSDYN_CLIENT_USERNAME"):
        load_spot_credentials(None, {})
    with pytest.raises(CredentialsError, match="cannot be opened"):
        load_spot_credentials(tmp_path / "nope", {})
    with pytest.raises(CredentialsError, match="PASSWORD"):
        load_spot_credentials(None, {"BOSDYN_CLIENT_USERNAME": "op"})
    d = tmp_path / "dir"
    d.mkdir(mode=0o700)
    with pytest.raises(CredentialsError, match="regular file"):
        load_spot_credentials(d, {})


def test_symlink_refused(tmp_path: Path) -> None:
    target = _creds_file(tmp_path, 0o600)
    link = tmp_path / "link"
    link.symlink_to(target)
    with pytest.raises(CredentialsError):
        load_spot_credentials(link, {})


def test_redact_scrubs_values_and_secret_keys() -> None:
    register_secret("tok-123456")
    data = {
        "base": {"hostname": "spot", "password": "pw", "credentials_file": "/home/x/creds"},
        "note": "login with tok-123456 failed",
        "list": [Secret("abcd-9999"), "abcd-9999"],
        "api_key": None,
    }
    out = redact(data)
    assert out["base"]["password"] == REDACTED
    assert out["base"]["credentials_file"] == "/home/x/creds"  # a path, not a secret
    assert out["note"] == f"login with {REDACTED} failed"
    assert out["list"] == [REDACTED, REDACTED]
    assert out["api_key"] is None
    assert "tok-123456" not in json.dumps(out)


def test_log_filter(caplog: pytest.LogCaptureFixture) -> None:
    log = logging.getLogger("flamectl.test.creds")
    f = RedactingFilter()
    log.addFilter(f)
    try:
        secret = Secret("pa55-word-42")
        with caplog.at_level(logging.INFO, logger="flamectl.test.creds"):
            log.info("connecting with %s / %s", "op", secret.reveal())
            log.info("raw pa55-word-42 in the message")
    finally:
        log.removeFilter(f)
    assert "pa55-word-42" not in caplog.text
    assert caplog.text.count(REDACTED) == 2


def test_config_show_never_shows_environment_secrets(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("BOSDYN_CLIENT_USERNAME", "op")
    monkeypatch.setenv("BOSDYN_CLIENT_PASSWORD", "very-secret-pw")
    r = runner.invoke(app, ["config", "show"])
    assert r.exit_code == 0
    assert "very-secret-pw" not in r.output


def test_a_password_key_in_the_config_is_an_error_that_does_not_echo_it(tmp_path: Path) -> None:
    from flamectl.config import DEFAULT_CONFIG, load_config

    text = DEFAULT_CONFIG.read_text().replace(
        "base:\n  backend: sim", "base:\n  backend: sim\n  password: oops-secret"
    )
    p = tmp_path / "c.yaml"
    p.write_text(text.replace("../calib", str(DEFAULT_CONFIG.parent.parent / "calib")))
    with pytest.raises(ConfigError) as ei:
        load_config(p)
    assert "oops-secret" not in str(ei.value)


# -- flamectl torch ---------------------------------------------------------------------------------


def test_torch_status_and_reset(state_dir_path: Path) -> None:
    r = runner.invoke(app, ["torch", "status", "--json"])
    assert r.exit_code == 0, r.output
    st = json.loads(r.output)
    assert st["locked"] is False
    assert st["torch"] == "sim"
    assert Path(st["state_file"]).parent == state_dir_path
    LockoutStore("sim").lock("2 consecutive failed ignition trials")
    r = runner.invoke(app, ["torch", "status"])
    assert "LOCKED OUT" in r.output
    assert "flamectl torch reset" in r.output
    r = runner.invoke(app, ["torch", "reset"], input="n\n")
    assert r.exit_code != 0
    assert LockoutStore("sim").load().locked
    r = runner.invoke(app, ["torch", "reset"], input="y\n")
    assert r.exit_code == 0, r.output
    assert "lockout cleared" in r.output
    st = LockoutStore("sim").load()
    assert not st.locked
    assert st.history[-1]["event"] == "reset"
    r = runner.invoke(app, ["torch", "reset", "--yes"])
    assert "nothing to reset" in r.output


def test_relay_torch_status_warns_about_the_missing_watchdog() -> None:
    from flamectl.config import DEFAULT_CONFIG

    cfg = DEFAULT_CONFIG.parent / "spot-z1.yaml"
    r = runner.invoke(app, ["torch", "status", "-c", str(cfg)])
    assert r.exit_code == 0, r.output
    out = " ".join(r.output.split())
    # issue 16: the torch supervisor process guards a relay board; the host must stay up
    assert "relies on the host computer staying up" in out
    assert "leaves the gas as it was" not in out
    assert "relay" in out


def test_corrupt_lockout_file_counts_as_locked(state_dir_path: Path) -> None:
    store = LockoutStore("sim")
    store.path.parent.mkdir(parents=True, exist_ok=True)
    store.path.write_text("{not json")
    assert store.load().locked
    r = runner.invoke(app, ["torch", "status"])
    assert "LOCKED OUT" in r.output
    runner.invoke(app, ["torch", "reset", "-y"])
    assert not store.load().locked


def test_state_dir_resolution(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from flamectl.safety.lockout import state_dir, torch_id

    monkeypatch.delenv("FLAMECTL_STATE_DIR")
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path / "xdg"))
    assert state_dir() == tmp_path / "xdg" / "flamectl"
    monkeypatch.delenv("XDG_STATE_HOME")
    assert state_dir() == Path(os.path.expanduser("~")) / ".local" / "state" / "flamectl"
    assert torch_id("relay", "/dev/ttyUSB0") == "relay-dev-ttyUSB0"
    assert torch_id("sim") == "sim"


def test_fifo_credentials_file_is_refused_without_blocking(tmp_path: Path) -> None:
    import threading

    fifo = tmp_path / "creds"
    os.mkfifo(fifo, 0o600)
    out: list[BaseException] = []

    def read() -> None:
        try:
            load_spot_credentials(fifo, {})
        except BaseException as err:
            out.append(err)

    th = threading.Thread(target=read, daemon=True)
    th.start()
    th.join(5.0)
    assert out, "reading a FIFO credentials file blocked"
    assert isinstance(out[0], CredentialsError) and "not a regular file" in str(out[0])


def test_credentials_behind_a_symlinked_folder_are_refused(tmp_path: Path) -> None:
    real = tmp_path / "real"
    real.mkdir(mode=0o700)
    _creds_file(real, 0o600)
    (tmp_path / "link").symlink_to(real)
    with pytest.raises(CredentialsError, match="symlinked folder"):
        load_spot_credentials(tmp_path / "link" / "spot-creds", {})
    assert load_spot_credentials(real / "spot-creds", {}).username == "admin"


def test_credentials_in_a_world_writable_folder_are_refused(tmp_path: Path) -> None:
    d = tmp_path / "shared"
    d.mkdir()
    d.chmod(0o777)
    _creds_file(d, 0o600)
    with pytest.raises(CredentialsError, match="writable by group/others"):
        load_spot_credentials(d / "spot-creds", {})


def _config_with(tmp_path: Path, creds: Path | None, file: str = "c.yaml", **top: object) -> Path:
    import yaml

    from flamectl.config import DEFAULT_CONFIG

    data = yaml.safe_load(DEFAULT_CONFIG.read_text())
    for cam in ("cam0", "cam1", "rgbd"):
        data["cameras"][cam]["calibration"] = str(
            (DEFAULT_CONFIG.parent / data["cameras"][cam]["calibration"]).resolve()
        )
    data["arm"]["calibration"] = str((DEFAULT_CONFIG.parent / data["arm"]["calibration"]).resolve())
    if creds is not None:
        data["base"]["credentials_file"] = str(creds)
    data.update(top)
    p = tmp_path / file
    p.write_text(yaml.safe_dump(data))
    return p


def test_a_secret_typed_into_a_config_field_is_scrubbed_everywhere(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """config show, validation errors and trial.yaml never show a registered secret."""
    from flamectl.config import load_config
    from flamectl.mission.trialdir import TrialDir

    d = tmp_path / "creds"
    d.mkdir(mode=0o700)
    creds = _creds_file(d, 0o600, "username: admin\npassword: file-pw-7Hq2x\n")
    # the file's password pasted into the config's name: shown by config show before the fix
    cfg_path = _config_with(tmp_path, creds, name="run file-pw-7Hq2x")
    r = runner.invoke(app, ["config", "show", "-c", str(cfg_path)])
    assert r.exit_code == 0, r.output
    assert "file-pw-7Hq2x" not in r.output and REDACTED in r.output
    # an environment secret in a field of the wrong type: the validation error scrubs it
    monkeypatch.setenv("BOSDYN_CLIENT_PASSWORD", "env-pw-9Zk4v")
    register_secret("env-pw-9Zk4v")
    bad = _config_with(tmp_path, None, "bad.yaml", name=["env-pw-9Zk4v"])
    with pytest.raises(ConfigError) as err:
        load_config(bad)
    assert "env-pw-9Zk4v" not in str(err.value)
    # the trial folder's config snapshot
    cfg = load_config(cfg_path)
    td = TrialDir(
        tmp_path / "trial-001",
        1,
        config_snapshot=cfg.model_dump(mode="json"),
        meta={"config_file": "file-pw-7Hq2x.yaml"},
    )
    td.close()
    text = (tmp_path / "trial-001" / "trial.yaml").read_text()
    assert "file-pw-7Hq2x" not in text and REDACTED in text
