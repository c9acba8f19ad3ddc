"""The only place that talks to people: rich console on stderr for messages, stdout for results."""

from __future__ import annotations

import json
import math
from contextlib import contextmanager
from typing import Iterator

from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from idmbench.units import fmt_m  # noqa: F401  (the commands call output.fmt_m)

out = Console(highlight=False)
err = Console(stderr=True, highlight=False)


def error(message: str) -> None:
    err.print(f"[bold red]error:[/] {escape(message)}", soft_wrap=True)


def warn(message: str) -> None:
    err.print(f"[yellow]warning:[/] {escape(message)}", soft_wrap=True)


def print_json(obj: dict) -> None:
    """One JSON object on stdout (non-finite floats as null)."""
    print(json.dumps(_clean(obj), indent=2, sort_keys=False))


def _clean(o):
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    return o


@contextmanager
def progress(enabled: bool = True) -> Iterator[Progress]:
    """A transient progress display on stderr (silent when stderr is not a terminal)."""
    p = Progress(
        TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
        console=err, transient=True, disable=not enabled,
    )
    with p:
        yield p


@contextmanager
def status(message: str, enabled: bool = True) -> Iterator[None]:
    """A spinner with ``message`` on stderr while a long step runs (nothing when disabled)."""
    if not enabled:
        yield
        return
    with err.status(escape(message)):
        yield


def summary_table(title: str, rows: list[tuple[str, str]]) -> Table:
    t = Table(title=title, show_header=False, title_justify="left")
    t.add_column("", style="bold")
    t.add_column("")
    for k, v in rows:
        t.add_row(escape(k), escape(v))
    return t
