"""``idmbench`` command line: thin click commands over the library.

Every expected failure is an :class:`~idmbench.errors.IdmbenchError`; it is printed as one red
line on stderr and the exit code is 1 (click's own usage errors exit 2). No tracebacks.
"""

from __future__ import annotations

import importlib
import os
import sys

# Before numpy loads: OpenBLAS's thread pool makes the many tiny matrix calls of the plant and
# the fits 20-500x slower on a shared 2-core machine; one thread is faster here.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import click

from idmbench import __version__
from idmbench.cli import output
from idmbench.errors import IdmbenchError


_COMMANDS = {
    "run": "bench_cmds", "sim": "bench_cmds", "info": "bench_cmds", "plot": "plot_cmd", "identify": "ident_cmd",
    "characterize": "diagnose_cmd", "diagnose": "diagnose_cmd", "session": "session_cmd",
    "balance": "planar_cmds", "thesis": "planar_cmds", "track": "track_cmd",
    "goto": "goto_cmd", "calibrate": "goto_cmd",  # closed loop (docs/closed-loop.md)
}
"""Each command's module in idmbench.cli (the command is its attribute of the same name)."""


class _LazyGroup(click.Group):
    """Imports a command's module when the command is used or listed (``--help``), so that
    ``idmbench sim`` does not load the other commands (click's lazy-subcommand pattern)."""

    def list_commands(self, ctx: click.Context | None) -> list[str]:
        return sorted(set(_COMMANDS) | set(self.commands))

    def get_command(self, ctx: click.Context | None, cmd_name: str) -> click.Command | None:
        if cmd_name not in self.commands and cmd_name in _COMMANDS:
            module = importlib.import_module(f"idmbench.cli.{_COMMANDS[cmd_name]}")
            self.add_command(getattr(module, cmd_name), cmd_name)
        return self.commands.get(cmd_name)


@click.group(cls=_LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="idmbench")
def cli() -> None:
    """Bench controller for piezoelectric stick-slip positioners (impact drive mechanisms)."""


def commands() -> dict[str, click.Command]:
    """Every command by name (each module imported)."""
    return {name: cli.get_command(None, name) for name in cli.list_commands(None)}


def main(argv: list[str] | None = None) -> None:
    try:
        cli.main(args=argv, prog_name="idmbench", standalone_mode=False)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    except click.ClickException as exc:
        exc.show()
        sys.exit(exc.exit_code)
    except (click.Abort, KeyboardInterrupt):
        output.error("interrupted")
        sys.exit(130)
    except IdmbenchError as exc:
        output.error(str(exc))
        sys.exit(getattr(exc, "exit_code", 1))
    except ValueError as exc:  # range checks of the model layer (already one sentence)
        output.error(str(exc))
        sys.exit(1)
    sys.exit(0)


if __name__ == "__main__":  # pragma: no cover
    main()
