"""``idmbench`` command line: thin click commands over the library.

Every expected failure is an :class:`~idmbench.errors.IdmbenchError`; it is printed as one red
line on stderr and the exit code is 1 (click's own usage errors exit 2). No tracebacks.
"""

from __future__ import annotations

import os
import sys

# Before numpy loads: OpenBLAS's thread pool makes the many tiny matrix calls of the plant and
# the fits 20-500x slower on a shared 2-core machine; one thread is faster here.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import click

from idmbench import __version__
from idmbench.cli import output
from idmbench.errors import IdmbenchError


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="idmbench")
def cli() -> None:
    """Bench controller for piezoelectric stick-slip positioners (impact drive mechanisms)."""


def _register() -> None:
    from idmbench.cli import bench_cmds, diagnose_cmd, goto_cmd, ident_cmd, planar_cmds, plot_cmd, session_cmd, track_cmd

    for command in (bench_cmds.run, bench_cmds.sim, plot_cmd.plot, bench_cmds.info, ident_cmd.identify,
                    diagnose_cmd.characterize, diagnose_cmd.diagnose, session_cmd.session, planar_cmds.balance,
                    planar_cmds.thesis, track_cmd.track):
        cli.add_command(command)
    cli.add_command(goto_cmd.goto), cli.add_command(goto_cmd.calibrate)  # closed loop (docs/closed-loop.md)


_register()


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
