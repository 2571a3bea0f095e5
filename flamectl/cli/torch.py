"""``flamectl torch``: the torch controller's persisted state (lockout) and its manual reset."""

from __future__ import annotations

import getpass
import json
from typing import TYPE_CHECKING, Annotated

import typer
from rich.markup import escape

from flamectl.cli.common import ConfigOpt, console, get_config

if TYPE_CHECKING:  # flamectl.safety loads the controller (scipy, OpenCV): not for --help
    from flamectl.safety.lockout import LockoutStore

app = typer.Typer(
    help="Torch controller state: lockout status and the manual reset.", no_args_is_help=True
)


def _store(config: ConfigOpt) -> tuple[LockoutStore, str, bool]:
    from flamectl.safety.lockout import LockoutStore, torch_id

    cfg = get_config(config, check_files=False)
    backend = cfg.torch.backend
    store = LockoutStore(torch_id(backend, cfg.torch.port))
    hw = backend == "tcu" or (
        backend == "sim" and bool(getattr(cfg.sim, "torch_hardware_watchdog", False))
    )
    return store, backend, hw


@app.command("status")
def status(
    config: ConfigOpt = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the state as JSON.")] = False,
) -> None:
    """Show whether the configured torch is locked out (and why), and its failed-ignition count."""
    store, backend, hw_watchdog = _store(config)
    st = store.load()
    if as_json:
        data = {
            "torch": store.torch,
            "backend": backend,
            "state_file": str(store.path),
            "locked": st.locked,
            "reason": st.reason,
            "since": st.since,
            "failed_ignitions": st.failed_ignitions,
            "hardware_watchdog": hw_watchdog,
        }
        typer.echo(json.dumps(data))
        return
    if st.locked:
        console.print(
            f"[bold red]LOCKED OUT[/bold red] {escape(store.torch)}: {escape(st.reason or '')} "
            f"(since {escape(st.since or 'unknown')})",
            soft_wrap=True,
        )
        console.print("clear it with: flamectl torch reset")
    else:
        console.print(
            f"[green]ready[/green] {escape(store.torch)} "
            f"(failed ignitions in a row: {st.failed_ignitions})"
        )
    console.print(f"state file: {escape(str(store.path))}", highlight=False, soft_wrap=True)
    if not hw_watchdog:
        from flamectl.safety.controller import NO_WATCHDOG_WARNING, SUPERVISED_WARNING

        # relay and sim torches are switched by the torch supervisor process (issue 16)
        warning = SUPERVISED_WARNING if backend in ("relay", "sim") else NO_WATCHDOG_WARNING
        console.print(f"[yellow]warning:[/yellow] {warning}", soft_wrap=True)


@app.command("reset")
def reset(
    config: ConfigOpt = None,
    yes: Annotated[bool, typer.Option("--yes", "-y", help="Do not ask for confirmation.")] = False,
) -> None:
    """Clear a torch lockout (after finding and fixing why the ignition failed)."""
    store, _, _ = _store(config)
    st = store.load()
    if not st.locked and st.failed_ignitions == 0:
        console.print(f"{escape(store.torch)} is not locked out; nothing to reset")
        return
    if st.locked and not yes:
        typer.confirm(
            f"Torch {store.torch} is locked out ({st.reason}). Clear the lockout?", abort=True
        )
    try:
        by = getpass.getuser()
    except Exception:
        by = None
    old = store.reset(by=by)
    what = f"lockout cleared ({old.reason})" if old.locked else "failed-ignition count cleared"
    console.print(f"[green]{escape(what)}[/green]: {escape(store.torch)}", soft_wrap=True)
