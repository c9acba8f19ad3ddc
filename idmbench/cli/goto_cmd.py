"""``idmbench goto`` (closed-loop moves) and ``idmbench calibrate steps`` (the step-size map)."""

from __future__ import annotations

import datetime as _dt
import os

import click

from idmbench.cli import output
from idmbench.cli.bench_cmds import link_options
from idmbench.errors import BenchFault, ConfigError


def _stamp() -> str:
    return _dt.datetime.now().strftime("%Y%m%d-%H%M%S-%f")[:-3]


def _bench_options(f):
    opts = [
        click.option("--model", "use_model", is_flag=True, help="Run on the host's own model of the bench (no link)."),
        click.option("--device", "device_file", type=click.Path(dir_okay=False), default=None,
                     help="Device profile TOML (emulator / model)."),
        click.option("--port", default=None, help="Device port or pyserial URL. Default: start the emulator."),
        click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of the table."),
    ]
    for o in reversed(opts):
        f = o(f)
    return f


@click.command(context_settings={"ignore_unknown_options": True})
@click.argument("targets", nargs=-1)
@click.option("--target", "target_opts", multiple=True, metavar="LENGTH",
              help="A target (repeatable; the same as TARGETS, for session files).")
@click.option("--targets", "targets_file", type=click.Path(dir_okay=False), default=None,
              help="A file of targets, one per line (12.5um), moved to in order.")
@click.option("--stage", type=click.Choice(["linear", "planar"]), default="linear", show_default=True,
              help="planar: TARGETS are X Y THETA (e.g. 20um -5um 100urad) on the 2-D stage.")
@click.option("--tol", default=None, metavar="LENGTH", help="Window half-width around the target (>= one laser count); "
              "planar: the radius in x, y. [default: 5nm; planar 10nm]")
@click.option("--tol-theta", "tol_theta", default="2urad", metavar="ANGLE", show_default=True,
              help="Planar: window half-width in theta (>= one theta count).")
@click.option("--dwell", metavar="TIME", default="50ms", show_default=True, help="Time inside the window before the move counts as settled.")
@click.option("--timeout", metavar="TIME", default="5s", show_default=True, help="The move fails if not settled by then.")
@click.option("--hold", metavar="TIME", default="0s", show_default=True, help="Keep holding the target this long after settling.")
@click.option("--max-amp", "max_amp_v", type=float, default=100.0, show_default=True, help="Largest step amplitude, V.")
@click.option("--freq", "freq_hz", type=float, default=None, help="Step frequency, Hz (default: the step map's, else 500).")
@click.option("--map", "map_file", type=click.Path(dir_okay=False), default=None,
              help="Step-size map CSV (idmbench calibrate steps); planar: the planar step table "
              "(calibrate steps --stage planar). Default: measure it first.")
@click.option("--out", "out_file", type=click.Path(dir_okay=False), default=None,
              help="Recording CSV (several targets: NAME-001.csv, ...; default runs/<time>-goto.csv).")
@_bench_options
@link_options
def goto(use_model, port, as_json, link, **kw):
    """Move to TARGET (12.5um, -3mm, ...) in closed loop on the laser and hold it.

    With --stage planar: move the plate to X Y THETA (lengths and an angle with units: um, nm, mm;
    urad, mrad, deg)."""
    from idmbench.experiment.goto import MoveFailed

    if kw["stage"] == "planar":
        _goto_planar(use_model, port, as_json, link, kw)
        return
    req = goto_request(kw)  # everything is validated before the bench is touched
    device_file = kw["device_file"]
    if use_model:
        from idmbench.experiment.goto import simulate_goto

        _, results = simulate_goto(req)
        _report(results, as_json, "goto (host model)")
        if results[-1].status == "failed":
            raise MoveFailed(f"move to {output.fmt_m(results[-1].target_m)} failed: {results[-1].reason} "
                             f"after {results[-1].steps} steps; recording kept")
        return
    from idmbench.experiment.bench import open_bench
    from idmbench.experiment.goto import goto_on_bench

    with output.progress(enabled=not as_json) as prog:
        task = prog.add_task("moving", total=None)
        with open_bench(port=port, device_file=device_file, **link) as bench:
            try:
                results = goto_on_bench(bench, req, progress=lambda done, total: prog.update(task, completed=done, total=total))
            except (MoveFailed, BenchFault) as exc:
                if getattr(exc, "results", None):
                    _report(exc.results, as_json, "goto (failed)")
                raise
    _report(results, as_json, "goto")


def _target_words(kw: dict) -> list[str]:
    """The TARGET words given (arguments, then --target options); an unknown option among them refused."""
    targets = list(kw.get("targets") or ()) + list(kw.get("target_opts") or ())
    bad = [t for t in targets if t.startswith("--")]
    if bad:
        raise ConfigError(f"no such option: {bad[0]}")
    return targets


def _move_options(kw: dict) -> dict:
    """The options a 1-D and a planar move share, parsed (s, V, Hz, files), for ``from_options``."""
    from idmbench.units import parse_duration

    return {"dwell_s": parse_duration(kw["dwell"], "--dwell"), "timeout_s": parse_duration(kw["timeout"], "--timeout"),
            "hold_s": parse_duration(kw["hold"], "--hold"), "max_amp_v": kw["max_amp_v"], "freq_hz": kw["freq_hz"],
            "step_map_file": kw["map_file"], "device_file": kw["device_file"],
            "out": kw["out_file"] or os.path.join("runs", f"{_stamp()}-goto.csv")}


def goto_request(kw: dict):
    """The GotoRequest of the command's parameters (also used by ``session run --dry-run``)."""
    from idmbench.experiment.goto import GotoRequest, read_targets
    from idmbench.units import parse_length

    values = [parse_length(t, "target") for t in _target_words(kw)]
    if kw.get("targets_file"):
        values += read_targets(kw["targets_file"])
    if not values:
        raise ConfigError("give a TARGET (e.g. idmbench goto 12.5um) or --targets FILE")
    return GotoRequest.from_options(targets_m=values, tol_m=parse_length(kw.get("tol") or "5nm", "--tol"),
                                    **_move_options(kw))


def planar_goto_request(kw: dict):
    """The PlanarGotoRequest of the command's parameters: exactly three targets, X Y THETA."""
    from idmbench.experiment.bench import planar_profile
    from idmbench.experiment.planar_goto import PlanarGotoRequest
    from idmbench.units import parse_angle, parse_length

    targets = _target_words(kw)
    if kw.get("targets_file"):
        raise ConfigError("--targets FILE is for the linear stage; give X Y THETA with --stage planar")
    if len(targets) != 3:
        raise ConfigError(f"--stage planar needs X Y THETA (e.g. 20um -5um 100urad), got {len(targets)} value(s)")
    target = (parse_length(targets[0], "X"), parse_length(targets[1], "Y"), parse_angle(targets[2], "THETA"))
    return PlanarGotoRequest.from_options(
        target=target, tol_m=parse_length(kw.get("tol") or "10nm", "--tol"),
        tol_rad=parse_angle(kw.get("tol_theta") or "2urad", "--tol-theta"), **_move_options(kw),
        profile=planar_profile(kw["device_file"]))


def _goto_planar(use_model, port, as_json, link, kw) -> None:
    from idmbench.experiment.goto import MoveFailed
    from idmbench.experiment.planar_goto import planar_goto_on_bench, simulate_planar_goto

    req = planar_goto_request(kw)  # everything is validated before the bench is touched
    if use_model:
        _, res = simulate_planar_goto(req)
        _report_planar(res, as_json, "goto --stage planar (host model)")
        if res.status == "failed":
            raise MoveFailed(f"planar move failed: {res.reason} after {res.steps} steps; recording kept")
        return
    from idmbench.experiment.bench import open_bench

    with output.progress(enabled=not as_json) as prog:
        task = prog.add_task("moving", total=None)
        with open_bench(port=port, device_file=kw["device_file"], stage="planar", **link) as bench:
            try:
                res = planar_goto_on_bench(bench, req, progress=lambda done, total: prog.update(task, completed=done,
                                                                                                total=total))
            except (MoveFailed, BenchFault) as exc:
                if getattr(exc, "results", None):
                    _report_planar(exc.results[0], as_json, "goto --stage planar (failed)")
                raise
    _report_planar(res, as_json, "goto --stage planar")


def _report_planar(r, as_json: bool, title: str) -> None:
    from idmbench.experiment.planar_goto import fmt_rad

    if as_json:
        output.print_json(r.as_json())
        return
    x, y, th = r.target
    ex, ey = r.final_error_xy_m or (None, None)
    output.out.print(output.summary_table(title, [
        ("target", f"x {output.fmt_m(x)}, y {output.fmt_m(y)}, theta {fmt_rad(th)}"),
        ("status", r.status + (f" ({r.reason})" if r.reason else "")),
        ("final error", f"{output.fmt_m(r.final_error_m)} (x {output.fmt_m(ex)}, y {output.fmt_m(ey)}), "
                        f"theta {fmt_rad(r.final_error_rad)}"),
        ("settle time", "-" if r.settle_time_s is None else f"{r.settle_time_s:.4f} s"), ("steps", str(r.steps)),
        ("max error holding", f"{output.fmt_m(r.max_error_while_holding_m)}, {fmt_rad(r.max_error_while_holding_rad)}"),
        ("recording", str(r.out) if r.out else "-")]))


def _report(results, as_json: bool, title: str) -> None:
    if as_json:
        if len(results) == 1:
            output.print_json(results[0].as_json())
        else:
            output.print_json({"moves": [r.as_json() for r in results],
                               "settled": sum(r.status in ("settled", "holding") for r in results),
                               "max_abs_final_error_m": max((abs(r.final_error_m) for r in results
                                                             if r.final_error_m is not None), default=None)})
        return
    from rich.table import Table

    t = Table(title=title, title_justify="left")
    for col in ("target", "status", "final error", "settle time", "steps", "overshoot", "max error holding", "recording"):
        t.add_column(col)
    for r in results:
        t.add_row(output.fmt_m(r.target_m), r.status + (f" ({r.reason})" if r.reason else ""),
                  output.fmt_m(r.final_error_m), "-" if r.settle_time_s is None else f"{r.settle_time_s:.4f} s",
                  str(r.steps), output.fmt_m(r.overshoot_m), output.fmt_m(r.max_error_while_holding_m),
                  str(r.out) if r.out else "-")
    output.out.print(t)


@click.group()
def calibrate() -> None:
    """Calibrations the other commands use."""


@calibrate.command("steps")
@click.option("--out", "out_file", type=click.Path(dir_okay=False), default=None,
              help="Step-size map CSV to write (default runs/<time>-stepmap.csv).")
@click.option("--freq", "freq_hz", type=float, default=500.0, show_default=True, help="Step frequency, Hz.")
@click.option("--record", "record_file", type=click.Path(dir_okay=False), default=None,
              help="Also keep the calibration run's recording (bench only).")
@click.option("--stage", type=click.Choice(["linear", "planar"]), default="linear", show_default=True,
              help="planar: the planar step table (eight step kinds: coarse cycles and single steps).")
@click.option("--steps", "step_kind", type=click.Choice(["both", "plain"]), default="both", show_default=True,
              help="Linear stage: measure the plain and the shaped single steps (ZVD-shaped, bounded acceleration: they "
                   "reach further against a cable), or the plain ones only.")
@click.option("--shaper-half-ticks", type=int, default=None,
              help="Shaped steps: the ZVD spacing, ticks (half the ringing period, e.g. from identify); "
                   "default: measured first by a ringing probe run.")
@_bench_options
@link_options
def steps(out_file, freq_hz, record_file, stage, step_kind, shaper_half_ticks, use_model, device_file, port, as_json,
          link):
    """Measure the step-size map (single-step size vs amplitude, forward and backward).

    With --stage planar: the planar step table (what a coarse cycle and a single step at each of
    17 amplitudes of each of the eight kinds do to x, y, theta)."""
    if stage == "planar":
        _steps_planar(out_file, freq_hz, record_file, use_model, device_file, port, as_json, link)
        return
    from pathlib import Path

    from idmbench.experiment.bench import check_writable
    from idmbench.experiment.goto import CalibrationPlan, calibrate_on_bench, calibrate_on_model
    from idmbench.model.profile import ProfileError, load_profile

    out = Path(out_file or os.path.join("runs", f"{_stamp()}-stepmap.csv"))
    check_writable(out)
    plan = CalibrationPlan(freq_hz, steps=step_kind, shaper_half_ticks=shaper_half_ticks)
    try:
        plan.probe()
    except ValueError as exc:
        raise ConfigError(f"--freq: {exc}") from None
    if use_model:
        try:
            profile = load_profile(device_file)
        except ProfileError as exc:
            raise ConfigError(str(exc)) from None
        if profile.is_planar:
            raise ConfigError("a planar device profile: use calibrate steps --stage planar")
        m = calibrate_on_model(profile, plan)
    else:
        from idmbench.experiment.bench import open_bench

        with open_bench(port=port, device_file=device_file, **link) as bench:
            m = calibrate_on_bench(bench, plan, Path(record_file) if record_file else None)
    from idmbench.api.bench import calibration_json

    obj = calibration_json(m, m.write(out))
    fwd, bwd = obj["largest_forward_m"], obj["largest_backward_m"]
    if as_json:
        output.print_json(obj)
        return
    output.out.print(output.summary_table("calibrate steps", [
        ("step map", str(out)), ("step frequency", f"{m.freq_hz:g} Hz"), ("amplitudes", str(len(m.amp_v))),
        ("largest forward step", output.fmt_m(fwd)), ("largest backward step", output.fmt_m(bwd)),
        ("steps", f"shaped, ZVD spacing {m.shaper_half_ticks} ticks" + (f" (ringing {float(m.meta['ringing_hz']):.0f} Hz)"
                                                                          if "ringing_hz" in m.meta else "")
         if m.shaper_half_ticks else "plain")]))


def _steps_planar(out_file, freq_hz, record_file, use_model, device_file, port, as_json, link) -> None:
    from pathlib import Path

    import numpy as np

    from idmbench.experiment.bench import check_writable
    from idmbench.experiment.planar_goto import (
        PlanarCalibrationPlan,
        calibrate_planar_on_bench,
        calibrate_planar_on_model,
        fmt_rad,
    )
    from idmbench.experiment.bench import planar_profile

    out = Path(out_file or os.path.join("runs", f"{_stamp()}-planar-steps.csv"))
    check_writable(out)
    plan = PlanarCalibrationPlan(freq_hz)
    try:
        plan.table()
    except ValueError as exc:
        raise ConfigError(f"--freq: {exc}") from None
    profile = planar_profile(device_file)  # the nominal planar stage without --device
    if use_model:
        m = calibrate_planar_on_model(profile, plan)
    else:
        from idmbench.experiment.bench import open_bench

        with open_bench(port=port, device_file=device_file, stage="planar", **link) as bench:
            m = calibrate_planar_on_bench(bench, plan, profile.planar_laser, Path(record_file) if record_file else None)
    m.write(out)
    pair = float(np.max(np.hypot(m.coarse[:6, 0], m.coarse[:6, 1])))
    rot = float(np.max(np.abs(m.coarse[6:, 2])))
    obj = {"out": str(out), "stage": "planar", "freq_hz": m.freq_hz, "amplitudes": len(m.amp_v),
           "largest_pair_cycle_m": pair, "largest_rotation_cycle_rad": rot, "source": m.meta.get("source", "")}
    if as_json:
        output.print_json(obj)
        return
    output.out.print(output.summary_table("calibrate steps --stage planar", [
        ("step table", str(out)), ("step frequency", f"{m.freq_hz:g} Hz"), ("amplitudes", str(len(m.amp_v))),
        ("largest pair cycle", output.fmt_m(pair)), ("largest rotation cycle", fmt_rad(rot))]))
