"""``idmbench ARGV`` run in the test's own process (for tests that patch the library)."""

from __future__ import annotations

import contextlib
import io

from idmbench.cli.main import main


def run_cli_in_process(argv: list[str]) -> tuple[int, str]:
    """(exit code, stderr) of ``idmbench ARGV``; an escaping exception fails the test."""
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            main(argv)
        except SystemExit as exc:
            return (exc.code if isinstance(exc.code, int) else 1), err.getvalue()
    return 0, err.getvalue()
