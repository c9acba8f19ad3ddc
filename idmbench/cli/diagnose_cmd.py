"""``idmbench diagnose`` and ``idmbench characterize``."""

from __future__ import annotations

import datetime as _dt
from pathlib import Path

import click

from idmbench.cli import output
from idmbench.cli.bench_cmds import link_options
from idmbench.errors import ConfigError


@click.command()
@click.argument("paths", nargs=-1, required=True, type=click.Path())
@click.option("--model", "model_file", type=click.Path(dir_okay=False), default=None, help="Model file or device profile ([plant] table; for planar recordings a planar profile's [planar] table): fixed masses, geometry, amplifier; start for k, c, d, mu.")
@click.option("--report", "report_dir", type=click.Path(file_okay=False), default=None, help="Also write plots and a Markdown report here.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def diagnose(paths, model_file, report_dir, as_json):
    """Where and why the model and the recordings disagree; model the missing physics.

    Planar recordings (``# stage: planar``) get the planar diagnosis (docs/diagnosis-planar.md)."""
    from idmbench.diagnose.planar_files import stage_of_paths

    if stage_of_paths(paths) == "planar":
        return _diagnose_planar(paths, model_file, report_dir, as_json)
    from idmbench.diagnose.engine import diagnose as run_diagnosis
    from idmbench.ident.modelfile import load_model
    from idmbench.recording import read_recordings

    model = load_model(model_file)
    recs = read_recordings(paths)
    with output.progress(enabled=not as_json) as prog:
        task = prog.add_task("diagnosing", total=1)

        def progress(what, i, n):
            prog.update(task, description=what, completed=i, total=n)

        d = run_diagnosis(recs, model, progress=progress)
    report = None
    if report_dir:
        from idmbench.diagnose.report import write_report

        report = write_report(d, report_dir)
    j = d.as_json()
    if report:
        j["report"] = str(report)
    if as_json:
        output.print_json(j)
        return
    _show(j)


def _diagnose_planar(paths, model_file, report_dir, as_json):
    from idmbench.diagnose.planar import diagnose_planar
    from idmbench.diagnose.planar_files import read_planar_recordings
    from idmbench.experiment.bench import planar_profile

    params = planar_profile(model_file).planar
    recs = read_planar_recordings(paths)
    with output.progress(enabled=not as_json) as prog:
        task = prog.add_task("diagnosing (planar)", total=1)
        d = diagnose_planar(recs, params, progress=lambda what, i, n: prog.update(task, description=what, completed=i, total=n))
    j = d.as_json()
    if report_dir:
        from idmbench.diagnose.planar_report import write_planar_report

        j["report"] = str(write_planar_report(d, report_dir))
    if as_json:
        output.print_json(j)
        return
    _show(j)


def _show(j: dict) -> None:
    from rich.table import Table

    colour = {"explained": "green", "no_discrepancy": "green", "unexplained": "yellow"}[j["verdict"]]
    o = output.out
    o.print(f"[bold {colour}]verdict: {j['verdict']}[/]   noise floor {j['noise_floor_m'] * 1e9:.3g} nm, "
            f"rms {j['rms_nominal_m'] * 1e9:.4g} nm after the nominal refit -> {j['rms_final_m'] * 1e9:.4g} nm")
    nf = j["nominal_fit"]
    if j.get("stage") == "planar":
        o.print("[bold]planar stage[/]: residual in x, y and R theta; the nominal model has three identical actuators")
    o.print(f"nominal refit: k = {nf['k']:.5g} N/m, c = {nf['c']:.5g} N s/m, d = {nf['d']:.5g} m/V, mu = {nf['mu']:.4g}")
    if j["effects"]:
        t = Table(title="missing physics", title_justify="left")
        for col in ("effect", "parameters", "delta BIC", "equivalent to"):
            t.add_column(col)
        for e in j["effects"]:
            ps = ", ".join(f"{k} = {v:.4g} +- {e['stderr'].get(k, float('nan')):.2g}" for k, v in e["params"].items())
            t.add_row(e["name"], ps, f"{e['delta_ic']:.1f}", ", ".join(e["equivalent_to"]) or "-")
        o.print(t)
        for e in j["effects"]:
            o.print(f"  [bold]{e['name']}[/]: {output.escape(e['evidence'])}")
    if j["locations"] or j["patterns"]:
        o.print("[bold]where:[/]")
        for p in j["patterns"]:
            o.print(f"  - {output.escape(p)}")
        for loc in j["locations"][:12]:
            o.print(f"  - {output.escape(loc['recording'])} ({loc['t_start_s']:.4f}-{loc['t_end_s']:.4f} s): {output.escape(loc['what'])}")
    disc = j.get("discovered")
    if disc:
        if disc["found"]:
            for term in disc["terms"]:
                o.print(f"[bold]discovered[/] ({term['library']}): {output.escape(term['equation'])}")
            o.print(f"  rms {disc['rms_before_m'] * 1e9:.4g} -> {disc['rms_after_m'] * 1e9:.4g} nm re-simulated with it; "
                    f"held-out residual x{disc['cv_ratio']:.2f} (leave-one-recording-out)")
        else:
            o.print(f"no term outside the library found: {output.escape(disc['notes'][-1] if disc['notes'] else '')}")
    t = Table(title="rms per recording (nm)", title_justify="left")
    for col in ("recording", "setup", "nominal", "final"):
        t.add_column(col)
    for name, r in j["recordings"].items():
        t.add_row(output.escape(name), r["setup"], f"{r['rms_nominal_m'] * 1e9:.4g}", f"{r['rms_final_m'] * 1e9:.4g}")
    o.print(t)
    for w in j["warnings"]:
        output.warn(w)
    if j.get("report"):
        o.print(f"report: {j['report']}")


@click.command()
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default=None, help="Folder for the recordings (default runs/<time>-characterize).")
@click.option("--port", default=None, help="Device port or pyserial URL. Default: start the emulator.")
@click.option("--device", "device_file", type=click.Path(dir_okay=False), default=None, help="Device profile for the auto-started emulator.")
@click.option("--stage", type=click.Choice(["linear", "planar"]), default="linear", show_default=True,
              help="planar: the planar stage's plan (docs/diagnosis-planar.md).")
@link_options
@click.option("--json", "as_json", is_flag=True)
def characterize(out_dir, port, device_file, stage, link, as_json):
    """Run the standard experiments that make every effect of the library identifiable."""
    if stage == "planar":
        return _characterize_planar(out_dir, port, device_file, link, as_json)
    from idmbench.experiment.bench import open_bench
    from idmbench.experiment.characterize import PLAN
    from idmbench.experiment.plan import run_plan, write_plan_index

    out = Path(out_dir) if out_dir else Path("runs") / f"{_dt.datetime.now():%Y%m%d-%H%M%S}-characterize"
    if device_file and not Path(device_file).exists():
        raise ConfigError(f"cannot read device profile {device_file}: no such file")
    total = sum(e.spec.total_ticks() for e in PLAN)
    with output.progress(enabled=not as_json) as prog:
        task = prog.add_task("characterize", total=len(PLAN))
        with open_bench(port=port, device_file=device_file, **link) as bench:
            paths = run_plan(bench, out, PLAN, progress=lambda name, i, n: prog.update(task, description=name, completed=i))
            device = bench.device_info()
    index = write_plan_index(out, PLAN, "idmbench characterize")
    result = {"out": str(out), "recordings": [str(p) for p in paths], "samples": total, "plan": str(index), "device": device}
    if as_json:
        output.print_json(result)
    else:
        output.out.print(output.summary_table("characterize", [("recordings", f"{len(paths)} in {out}"), ("samples", str(total)),
                                                               ("next", f"idmbench diagnose {out}")]))


def _characterize_planar(out_dir, port, device_file, link, as_json):
    import json

    from idmbench.diagnose.planar_plan import PLANAR_PLAN, plan_index
    from idmbench.experiment.bench import RunRequest, open_bench

    out = Path(out_dir) if out_dir else Path("runs") / f"{_dt.datetime.now():%Y%m%d-%H%M%S}-characterize-planar"
    if device_file and not Path(device_file).exists():
        raise ConfigError(f"cannot read device profile {device_file}: no such file")
    reqs = [RunRequest.for_planar(e.spec, device_file=device_file, out=str(out / f"{e.name}.csv"), plot=None)
            for e in PLANAR_PLAN]  # every run validated before anything moves
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    with output.progress(enabled=not as_json) as prog:
        task = prog.add_task("characterize (planar)", total=len(PLANAR_PLAN))
        with open_bench(port=port, device_file=device_file, stage="planar", **link) as bench:
            for i, (e, req) in enumerate(zip(PLANAR_PLAN, reqs)):
                prog.update(task, description=e.name, completed=i)
                paths.append(str(bench.run(req).out))
            device = bench.device_info()
    index = out / "plan.json"
    index.write_text(json.dumps(plan_index(PLANAR_PLAN), indent=2), encoding="utf-8")
    total = sum(e.spec.total_ticks() for e in PLANAR_PLAN)
    result = {"out": str(out), "recordings": paths, "samples": total, "plan": str(index), "device": device}
    if as_json:
        output.print_json(result)
    else:
        output.out.print(output.summary_table("characterize (planar)", [("recordings", f"{len(paths)} in {out}"),
                                                                         ("samples", str(total)),
                                                                         ("next", f"idmbench diagnose {out}")]))
