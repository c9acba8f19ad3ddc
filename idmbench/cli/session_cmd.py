"""``idmbench session run FILE.toml``: a scripted bench session with JUnit output."""

from __future__ import annotations

import datetime as _dt
import json
from pathlib import Path

import click

from idmbench.cli import output
from idmbench.errors import ConfigError, IdmbenchError, SessionFailed
from idmbench.experiment import script


@click.group()
def session() -> None:
    """Scripted bench sessions (for CI)."""


def _commands() -> dict:
    from idmbench.cli.main import commands

    return commands()


def _options(do: str) -> set[str] | None:
    cmd = _commands().get(do)
    if cmd is None:
        return None
    return {o.lstrip("-") for p in cmd.params for o in getattr(p, "opts", []) if o.startswith("--")}


def validate_step(sess: script.Session, step: script.Step, out_dir: Path) -> None:
    """Parse the step's command line exactly as the command would, and check every limit."""
    cmd = _commands()[step.do]
    argv = script.step_argv(sess, step, out_dir, _options(step.do))
    try:
        ctx = cmd.make_context(step.do, argv[1:], resilient_parsing=False)
    except click.ClickException as exc:
        raise ConfigError(f"step {step.name}: {exc.format_message()}") from None
    p = ctx.params
    if step.do in ("run", "sim"):
        from idmbench.cli.bench_cmds import _request

        _request(dict(p), step.do)  # ranges, profile, table, output path: as the command checks them
    if step.do == "goto":
        from idmbench.cli.goto_cmd import goto_request, planar_goto_request

        # targets within the travel, windows >= one count, times (and the planar angle) with units
        (planar_goto_request if p.get("stage") == "planar" else goto_request)(dict(p))
    amp, freq = p.get("amp_v"), p.get("freq_hz")
    lim = sess.limits
    if amp is not None and "max_amp_v" in lim and amp > lim["max_amp_v"]:
        raise ConfigError(f"step {step.name}: amplitude {amp:g} V above the session limit {lim['max_amp_v']:g} V")
    if freq is not None and "max_freq_hz" in lim and freq > lim["max_freq_hz"]:
        raise ConfigError(f"step {step.name}: frequency {freq:g} Hz above the session limit {lim['max_freq_hz']:g} Hz")


@session.command("run")
@click.argument("file", type=click.Path(dir_okay=False))
@click.option("--junit", "junit_file", type=click.Path(dir_okay=False), default=None, help="Write JUnit XML here.")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default=None, help="Folder for every recording and result (default: runs/session-<name>-<time>).")
@click.option("--dry-run", is_flag=True, help="Validate the file and every limit; touch nothing.")
@click.option("--json", "as_json", is_flag=True, help="Print the manifest as JSON.")
def run_session(file, junit_file, out_dir, dry_run, as_json):
    """Run the steps of FILE in order; exit 0 only when every step passed."""
    sess = script.load_session(file, _options)
    started = _dt.datetime.now().isoformat(timespec="seconds")
    out = Path(out_dir) if out_dir else Path("runs") / f"session-{sess.name}-{_dt.datetime.now():%Y%m%d-%H%M%S}"
    for step in sess.steps:  # everything is checked before the first step moves the bench
        try:
            validate_step(sess, step, out)
        except (IdmbenchError, ValueError) as exc:  # name the session file: the step alone is not enough
            raise ConfigError(f"session {sess.path}: {exc}" if str(sess.path) not in str(exc) else str(exc)) from None
    if dry_run:
        output.err.print(f"session {sess.name}: {len(sess.steps)} steps valid (dry run, nothing touched)")
        if as_json:
            output.print_json({"session": sess.name, "valid": True, "steps": [s.name for s in sess.steps]})
        return
    out.mkdir(parents=True, exist_ok=True)
    results = []
    with output.progress(enabled=not as_json) as prog:
        task = prog.add_task(f"session {sess.name}", total=len(sess.steps))
        for step in sess.steps:
            prog.update(task, description=f"{step.name} ({step.do})")
            results.append(script.run_step(sess, step, out, _options(step.do)))
            prog.advance(task)
    man = script.manifest(sess, results, out, started)
    (out / "manifest.json").write_text(json.dumps(man, indent=2, default=str))
    if junit_file:
        Path(junit_file).parent.mkdir(parents=True, exist_ok=True)
        Path(junit_file).write_bytes(script.junit_xml(sess, results))
    if as_json:
        output.print_json(man)
    else:
        rows = [(r.step.name, f"{r.status.upper()}  {r.duration_s:.1f} s  {r.message}") for r in results]
        rows.append(("manifest", str(out / "manifest.json")))
        output.out.print(output.summary_table(f"session {sess.name}", rows))
    if not man["passed"]:
        bad = [r.step.name for r in results if r.status != "passed"]
        raise SessionFailed(f"session {sess.name}: {len(bad)} of {len(results)} steps did not pass ({', '.join(bad)})") from None
