"""Closing a robot after a trial, and reporting what could not be closed in one line per device.

After a fault some devices are gone already (an unplugged relay board, an arm whose motors dropped
out): closing them fails, and that is expected. Each failure becomes one warning line on the
terminal and one ``close_failed`` event (device, step, why; for the torch whether the gas is known
closed and by what, read from the trial's own ``gas_open`` / ``gas_closed`` events); the full
traceback goes only to ``debug.log`` in the trial folder (and to the terminal at ``-vv``).
"""

from __future__ import annotations

import logging
import os
import traceback
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from flamectl.hardware.interfaces import CloseFailure, DeviceCloseError, Robot

log = logging.getLogger(__name__)

DEBUG_LOG = "debug.log"


def write_debug(debug_log: Path | None, what: str, err: BaseException) -> None:
    """Append ``err``'s full traceback under a ``what`` heading to the trial's debug log (fsync'd:
    it is written when something has just gone wrong) and log it at debug level (``-vv``)."""
    log.debug("%s", what, exc_info=err)
    if debug_log is None:
        return
    text = "".join(traceback.format_exception(type(err), err, err.__traceback__))
    try:
        with open(debug_log, "a", encoding="utf-8") as f:
            f.write(f"--- {what}\n{text}\n")
            f.flush()
            os.fsync(f.fileno())
    except OSError as oerr:
        log.warning("could not write the debug log %s: %s", debug_log, oerr)


def report_failure(what: str, err: BaseException, debug_log: Path | None) -> None:
    """One warning line ``what: why`` on the terminal; the traceback only in the debug log."""
    log.warning("%s: %s", what, " ".join(str(err).split()) or type(err).__name__)
    write_debug(debug_log, what, err)


def gas_status(failure: CloseFailure, events: Sequence[dict[str, Any]], unit_watchdog: bool) -> str:
    """Whether the gas is known closed after the torch could not be closed, and by what."""
    if failure.gas_open_readback is False:
        return "gas known closed: the torch reads back closed"
    if failure.gas_open_readback is True:
        return "gas reads back OPEN: shut the manual valve"
    gas = [e for e in events if e.get("event") in ("gas_open", "gas_closed")]
    if not gas:
        return "gas known closed: it was never opened this trial"
    last = gas[-1]
    t = f"t = {float(last.get('t', 0.0)):.3f} s"
    if last["event"] == "gas_open":
        return f"gas NOT known closed: opened at {t} and no close acknowledged since"
    if last.get("confirmed", True):
        return f"gas known closed: by the torch controller at {t} (acknowledged by the torch)"
    by = (
        "the control unit's dead-man timer closes it once the heartbeat stops"
        if unit_watchdog
        else "only the relay board's loss of power (normally-closed valve) closes it"
    )
    return (
        f"gas not confirmed closed: the torch controller's close at {t} was not acknowledged; {by}"
    )


def close_robot(robot: Robot, events: Any, debug_log: Path | None) -> list[dict[str, Any]]:
    """Close ``robot``; for every device that could not be closed: one warning line, one
    ``close_failed`` event (``events``: the trial's event log, or None after it is closed), the
    traceback in ``debug_log``. Returns the failure records (empty if all closed)."""
    try:
        robot.close()
        return []
    except DeviceCloseError as err:
        failures: Sequence[CloseFailure] = err.failures
    except Exception as err:  # a robot whose close does not collect its failures
        failures = [CloseFailure("robot", "close", err)]
    records = list(getattr(events, "records", []))
    watchdog = _unit_watchdog(robot)
    out: list[dict[str, Any]] = []
    for f in failures:
        rec: dict[str, Any] = {"device": f.device, "step": f.step, "reason": f.reason}
        line = f"could not close the {f.device} ({f.step}): {f.reason}"
        if f.device == "torch":
            rec["gas"] = gas_status(f, records, watchdog)
            line += f"; {rec['gas']}"
        log.warning("%s", line)
        write_debug(debug_log, f"closing the {f.device} ({f.step})", f.error)
        if events is not None:
            events.emit("close_failed", summary=line, **rec)
        out.append(rec)
    return out


def _unit_watchdog(robot: Robot) -> bool:
    try:
        return bool(robot.torch.hardware_watchdog)
    except Exception:
        return False
