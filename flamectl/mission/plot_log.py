"""The plot folder of ``flamectl run-plot``: written incrementally and crash-safe.

Layout::

    PLOTDIR/
      plot.json        {"format": "flamectl-plot/1", "plot": {boundary, rows}, "seed", "wind",
                        "flame_model", "config": snapshot, "map": {...} | null, "plan": {...} | null}
                        atomically replaced (the map and the plan are added before any gas opens)
      events.jsonl     the plot's own fsync'd events: plot_start, survey_done, plan, stop,
                       weed_start, dwell_start, weed_end, plot_stopped, plot_end (and resumed)
      truth.jsonl      simulator only: ground truth per weed / burn (the mission never reads it)
      result.json      atomic; written at creation (status "incomplete") and after every weed
      survey/          trial-folder format (flamectl.mission.trialdir): the survey's RGB-D views
      stop-NN[-rK]/    the parking burn of stop NN (rK: the K-th re-estimate or a resumed run)
      weed-ID[-rK]/    one trial folder per weed attempt

**The never-twice rule**: ``dwell_start`` is appended (and fsync'd) to ``events.jsonl`` *before*
the gas opens for a weed's dwell. A weed with a ``dwell_start`` (or a ``weed_end``) in the log is
done: ``--resume`` never flames it again, even if the process died mid-dwell (it then counts as
treated, attempt interrupted). A weed killed during its sighting burn (before ``dwell_start``) is
taken up again: a sighting is a short aiming burn, not a treatment.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from flamectl.errors import FormatError
from flamectl.io.atomic import JsonlAppender, atomic_write_text, read_jsonl, to_jsonable
from flamectl.io.events import EventLog

FORMAT = "flamectl-plot/1"


class PlotLogError(FormatError):
    """Not a plot folder, or a damaged one (never changed by the error)."""


@dataclass
class PlotState:
    """What the plot log says was done: weeds with a dwell started, weeds ended (id → record)."""

    dwelled: set[str] = field(default_factory=set)
    ended: dict[str, dict[str, Any]] = field(default_factory=dict)
    runs: int = 0

    def done(self, weed_id: str) -> bool:
        return weed_id in self.dwelled or weed_id in self.ended


class PlotDir:
    """Writer/reader of one plot folder (see the module docstring)."""

    def __init__(self, root: Path, header: dict[str, Any], now: Any) -> None:
        self.root = Path(root)
        self.header = header
        self.events = EventLog(self.root / "events.jsonl", now)
        self._truth: JsonlAppender | None = None

    # -- creation and opening ------------------------------------------------------------
    @classmethod
    def create(cls, root: Path, header: dict[str, Any], now: Any) -> PlotDir:
        root = Path(root)
        if (root / "plot.json").exists() or (root / "events.jsonl").exists():
            msg = f"{root}: a plot folder already exists here (use --resume {root})"
            raise PlotLogError(msg)
        root.mkdir(parents=True, exist_ok=True)
        head = {"format": FORMAT, **header, "map": None, "plan": None}
        atomic_write_text(root / "plot.json", json.dumps(to_jsonable(head), indent=1) + "\n")
        pd = cls(root, head, now)
        pd.write_result({"status": "incomplete", "reason": "the plot has not finished"})
        return pd

    @classmethod
    def open(cls, root: Path, now: Any) -> PlotDir:
        """An existing plot folder (PlotLogError, one line, if it is none or damaged)."""
        head = read_header(root)
        return cls(Path(root), head, now)

    # -- records -------------------------------------------------------------------------
    def update_header(self, **fields: Any) -> None:
        self.header.update(fields)
        atomic_write_text(
            self.root / "plot.json", json.dumps(to_jsonable(self.header), indent=1) + "\n"
        )

    def write_result(self, result: dict[str, Any]) -> None:
        atomic_write_text(
            self.root / "result.json", json.dumps(to_jsonable(result), indent=2) + "\n"
        )

    def truth(self, record: dict[str, Any]) -> None:
        if self._truth is None:
            self._truth = JsonlAppender(self.root / "truth.jsonl")
        self._truth.append(record)

    def truth_records(self) -> list[dict[str, Any]]:
        p = self.root / "truth.jsonl"
        return read_jsonl(p) if p.exists() else []

    def unit_path(self, name: str) -> Path:
        """A new sub-folder for ``name`` (``-r2``, ``-r3``... if one exists from before)."""
        p = self.root / name
        k = 2
        while p.exists():
            p = self.root / f"{name}-r{k}"
            k += 1
        return p

    def state(self) -> PlotState:
        return state_of(self.root)

    def close(self) -> None:
        self.events.close()
        if self._truth is not None:
            self._truth.close()


def read_header(root: Path) -> dict[str, Any]:
    """plot.json of ``root``, checked (PlotLogError naming the file otherwise)."""
    root = Path(root)
    p = root / "plot.json"
    if not root.is_dir():
        msg = f"{root}: no such plot folder"
        raise PlotLogError(msg)
    if not p.is_file():
        msg = f"{root}: not a plot folder (no plot.json)"
        raise PlotLogError(msg)
    try:
        head = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        msg = f"{p}: damaged plot log ({err})"
        raise PlotLogError(msg) from err
    if not isinstance(head, dict) or head.get("format") != FORMAT:
        msg = f"{p}: not a plot log (format is not {FORMAT!r})"
        raise PlotLogError(msg)
    for key in ("plot", "seed"):
        if key not in head:
            msg = f"{p}: damaged plot log (field {key!r} missing)"
            raise PlotLogError(msg)
    m = head.get("map")
    if m is not None and not (isinstance(m, dict) and isinstance(m.get("weeds"), list)):
        msg = f"{p}: damaged plot log (field 'map.weeds' is not a list)"
        raise PlotLogError(msg)
    return head


def read_plot_events(root: Path) -> list[dict[str, Any]]:
    """events.jsonl of a plot folder. A torn *last* line (a kill mid-write) is skipped; an
    unreadable line before it is damage (PlotLogError)."""
    p = Path(root) / "events.jsonl"
    if not p.exists():
        return []
    bad: list[str] = []
    recs = read_jsonl(p, warn=bad.append)
    if bad:
        try:
            lines = p.read_text(encoding="utf-8", errors="replace").splitlines()
        except OSError as err:
            msg = f"{p}: unreadable ({err})"
            raise PlotLogError(msg) from err
        # the JsonlAppender puts a torn line on its own; only such a line may follow nothing valid
        torn_ok = len(bad) == 1 and _only_last_bad(lines)
        if not torn_ok:
            msg = f"{p}: damaged plot log ({bad[0].split(': ', 1)[-1]})"
            raise PlotLogError(msg)
    for i, r in enumerate(recs):
        if "event" not in r:
            msg = f"{p}: damaged plot log (record {i + 1} has no 'event')"
            raise PlotLogError(msg)
    return recs


def _only_last_bad(lines: list[str]) -> bool:
    """Whether the only unparsable non-empty line is the last one written before a restart
    (followed only by valid lines of a resumed run, or nothing)."""
    bad = [i for i, ln in enumerate(lines) if ln.strip() and not _parses(ln)]
    if len(bad) != 1:
        return False
    i = bad[0]
    after = [ln for ln in lines[i + 1 :] if ln.strip()]
    return not after or json.loads(after[0]).get("event") in ("resumed", "plot_start")


def _parses(line: str) -> bool:
    try:
        return isinstance(json.loads(line), dict)
    except json.JSONDecodeError:
        return False


def state_of(root: Path) -> PlotState:
    """The never-twice state of a plot folder from its events (see the module docstring)."""
    st = PlotState()
    for e in read_plot_events(root):
        ev = e.get("event")
        if ev == "dwell_start":
            st.dwelled.add(str(e.get("weed")))
        elif ev == "weed_end":
            st.ended[str(e.get("weed"))] = e
        elif ev in ("plot_start", "resumed"):
            st.runs += 1
    return st
