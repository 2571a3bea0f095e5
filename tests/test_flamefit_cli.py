"""`flamectl flame-fit` end to end: a small synthetic session (one good frame, one empty view)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

sys.path.insert(0, str(Path(__file__).resolve().parent / "flame"))
from flame_synth import THRESHOLD_K, synth_flame

from flamectl.cli.main import app
from flamectl.io.capture import SessionWriter
from flamectl.io.fits import read_fits


def _session(root: Path) -> Path:
    sf = synth_flame(np.array([0.0, 0.02, 0.15]), np.array([0.01, 0.015, 0.02, 0.02, 0.015]))
    with SessionWriter(root, sf.cameras, THRESHOLD_K) as w:
        w.add(sf.images, sf.T_cam_nozzle, 0.0, labels={"wind": "light"})
        blank = {"cam0": sf.images["cam0"], "cam1": np.full_like(sf.images["cam1"], 290.0)}
        w.add(blank, sf.T_cam_nozzle, 0.1, labels={"wind": "strong"})
    return root


def test_flame_fit_both_models(tmp_path: Path) -> None:
    root = _session(tmp_path / "s")
    res = CliRunner().invoke(app, ["flame-fit", str(root), "--model", "both"])
    assert res.exit_code == 0, res.output
    assert "Circular Arc" in res.output and "Straight Line" in res.output
    for m in ("arc", "line"):
        fits = read_fits(root / f"fits-{m}.jsonl")
        assert list(fits) == ["000001", "000002"]
        good, bad = fits["000001"], fits["000002"]
        assert good["model"] == m and len(good["center"]) == len(good["radius"])
        assert set(good["score"]) == {"cam0", "cam1"} and good["ms"] > 0
        assert "error" in bad and "cam1" in bad["error"]
        lines = (root / f"fits-{m}.jsonl").read_text().splitlines()
        assert all(json.loads(x)["id"] for x in lines)


def test_flame_fit_out_threshold_and_bad_model(tmp_path: Path) -> None:
    root = _session(tmp_path / "s")
    out = tmp_path / "o" / "f.jsonl"
    res = CliRunner().invoke(app, ["flame-fit", str(root), "-o", str(out), "--threshold", "400"])
    assert res.exit_code == 0, res.output
    assert len(read_fits(out)) == 2
    res = CliRunner().invoke(app, ["flame-fit", str(root), "--model", "spline"])
    assert res.exit_code != 0


def _tree(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


def test_out_onto_an_input_is_refused_with_nothing_changed(tmp_path: Path) -> None:
    import os

    root = _session(tmp_path / "s")
    (tmp_path / "alias").symlink_to(root)
    before = _tree(root)
    images = sorted((root / "thermal").glob("*.png"))
    targets = [
        root / "frames.jsonl",
        root / "session.yaml",
        images[0],
        root,
        tmp_path / "alias" / "frames.jsonl",  # another spelling of an input
        root / "thermal" / ".." / "session.yaml",
    ]
    os.link(root / "frames.jsonl", tmp_path / "hardlink.jsonl")
    targets.append(tmp_path / "hardlink.jsonl")
    for out in targets:
        res = CliRunner().invoke(app, ["flame-fit", str(root), "-o", str(out)])
        assert res.exit_code != 0, out
        assert "refusing to overwrite an input" in str(res.exception), (out, res.exception)
        assert _tree(root) == before, out
    # --model both derives names from --out: frames-arc.jsonl is not an input, allowed
    res = CliRunner().invoke(
        app, ["flame-fit", str(root), "-m", "both", "-o", str(root / "frames.jsonl")]
    )
    assert res.exit_code == 0, res.output
    assert (root / "frames.jsonl").read_bytes() == before["frames.jsonl"]


def test_ctrl_c_mid_run_keeps_the_previous_fits(tmp_path: Path, monkeypatch) -> None:
    import flamectl.cli.flamefit as ff

    root = _session(tmp_path / "s")
    assert CliRunner().invoke(app, ["flame-fit", str(root)]).exit_code == 0
    fits = root / "fits-arc.jsonl"
    previous = fits.read_bytes()
    real, calls = ff.fit_frame, []

    def interrupted(*a, **k):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(ff, "fit_frame", interrupted)
    res = CliRunner().invoke(app, ["flame-fit", str(root)])
    assert res.exit_code != 0
    assert fits.read_bytes() == previous
    partial = root / "fits-arc.jsonl.partial"
    assert len(partial.read_text().splitlines()) == 1  # the fit made before Ctrl-C is kept


def test_session_is_parsed_once_per_run_not_once_per_frame(tmp_path: Path, monkeypatch) -> None:
    """The frame list is parsed a constant number of times, whatever the session length."""
    import flamectl.cli.flamefit as ff
    from flamectl.errors import FitError
    from flamectl.io.capture import Session

    sf = synth_flame(np.array([0.0, 0.02, 0.15]), np.array([0.01, 0.015, 0.02, 0.02, 0.015]))

    def fake_fit(*a, **k):  # the fit itself is not what is counted here
        raise FitError("not fitted in this test")

    monkeypatch.setattr(ff, "fit_frame", fake_fit)
    real_frames, parses = Session.frames, []

    def counting(self, *a, **k):
        parses.append(1)
        return real_frames(self, *a, **k)

    monkeypatch.setattr(Session, "frames", counting)
    counts = {}
    for n in (3, 30):
        root = tmp_path / f"s{n}"
        with SessionWriter(root, sf.cameras, THRESHOLD_K) as w:
            for i in range(n):
                w.add(sf.images, sf.T_cam_nozzle, 0.1 * i)
        parses.clear()
        res = CliRunner().invoke(app, ["flame-fit", str(root)])
        assert res.exit_code == 0, res.output
        assert len(read_fits(root / "fits-arc.jsonl")) == n
        counts[n] = len(parses)
    assert counts[3] == counts[30] <= 2, counts


def test_flame_fit_help_loads_neither_numpy_nor_the_config_schema() -> None:
    """``flame-fit --help`` (start-up, issue 15): the fits writer (numpy) loads when a fit runs,
    and the log redaction's import of the config's secrets does not build the pydantic schema."""
    import os
    import subprocess

    probe = (
        "import sys; sys.argv = ['flamectl', 'flame-fit', '--help']\n"
        "from flamectl.cli.main import main\n"
        "try:\n    main()\nexcept SystemExit:\n    pass\n"
        "bad = sorted(m for m in ('numpy', 'flamectl.config.schema', 'flamectl.config.loader')"
        " if m in sys.modules)\n"
        "sys.stderr.write('LOADED ' + ','.join(bad) + '\\n')\n"
    )
    repo = Path(__file__).resolve().parents[1]
    r = subprocess.run(
        [sys.executable, "-c", probe],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": str(repo)},
        timeout=60,
        check=True,
    )
    line = next(ln for ln in r.stderr.splitlines() if ln.startswith("LOADED"))
    assert line == "LOADED ", line
    assert "flame-fit" in r.stdout


def test_config_names_load_on_first_use() -> None:
    """The lazy ``flamectl.config`` still gives its names (and only those)."""
    import flamectl.config as cfg

    assert cfg.load_config.__module__ == "flamectl.config.loader"
    assert cfg.Config.__module__ == "flamectl.config.schema"
    from flamectl.config import DEFAULT_CONFIG, find_config

    assert find_config() == DEFAULT_CONFIG or find_config().name
    with pytest.raises(AttributeError, match="no_such_name"):
        cfg.no_such_name  # noqa: B018
