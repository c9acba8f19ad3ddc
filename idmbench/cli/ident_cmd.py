"""``idmbench identify``: k, c, d, mu from recordings, or from experiments it runs itself."""

from __future__ import annotations

from pathlib import Path

import click

from idmbench.cli import output
from idmbench.cli.bench_cmds import link_options
from idmbench.errors import ConfigError

_UNITS = {"k": "N/m", "c": "N s/m", "d": "m/V", "mu": ""}


@click.command()
@click.argument("recordings", nargs=-1, type=click.Path())
@click.option("--model", "model_file", type=click.Path(dir_okay=False), default=None,
              help="Model file (a [plant] table; any device profile works): M, m, g, the amplifier corner, "
                   "and k, c, d when no piezo recordings are given. Default: the nominal bench.")
@click.option("--out", "out_file", type=click.Path(dir_okay=False), default=None,
              help="Write the identified model (TOML) for --model / --device.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of the tables.")
@click.option("--save-dir", type=click.Path(file_okay=False), default=None,
              help="Without recordings: folder for the experiments' recordings (default runs/<time>-identify).")
@click.option("--port", default=None,
              help="Without recordings: device port or pyserial URL. Default: start the emulator.")
@click.option("--device", "device_file", type=click.Path(dir_okay=False), default=None,
              help="Without recordings and --port: device profile of the started emulator "
                   "(the estimator never reads it).")
@link_options
def identify(recordings, model_file, out_file, as_json, save_dir, port, device_file, link):
    """Identify k, c, d (piezo-rig recordings) and mu (IDM recordings).

    RECORDINGS are CSV files or folders of them. Without any, the identification experiments
    (piezo step/triangle/sawtooth, IDM forward/backward sawtooths) are run on the bench first
    and their recordings saved.
    """
    from idmbench.experiment.bench import check_writable
    from idmbench.ident import identify as run_identify
    from idmbench.ident import load_model, load_recordings, write_model
    from idmbench.ident.modelfile import model_effects

    if recordings and (port or device_file or save_dir):
        raise ConfigError("--port, --device and --save-dir only apply when no recordings are given")
    model = load_model(model_file)  # validated before anything runs
    ignored = model_effects(model_file)
    if out_file:
        check_writable(Path(out_file))
    saved = None
    if recordings:
        paths = list(recordings)
    else:
        paths, saved = _run_experiments(save_dir, port, device_file, link, as_json)
    recs = load_recordings(paths)
    result = run_identify(recs, model)
    if ignored:
        result.warnings.append(f"the model file's effects ({', '.join(ignored)}) are not used: identify fits "
                               f"the nominal model (M, m, g, amp_cutoff_hz and unidentified k, c, d come from it)")
    model_path = write_model(out_file, result, [r.name for r in recs]) if out_file else None
    if as_json:
        obj = result.as_json()
        obj["saved"] = str(saved) if saved else None
        obj["model_file"] = str(model_path) if model_path else None
        output.print_json(obj)
        return
    _report(result, saved, model_path)


def _run_experiments(save_dir, port, device_file, link, as_json):
    from idmbench.experiment.bench import open_bench
    from idmbench.ident.experiments import PLAN, default_save_dir, run_plan

    folder = Path(save_dir) if save_dir else default_save_dir()
    with output.progress(enabled=not as_json) as prog:
        task = prog.add_task("identification experiments", total=len(PLAN))

        def step(name, done, total):
            prog.update(task, completed=done, total=total, description=f"identify: {name}")

        with open_bench(port=port, device_file=device_file, **link) as bench:
            paths = run_plan(bench, folder, PLAN, step)
    if not as_json:
        output.err.print(f"recordings saved in {folder}")
    return [str(p) for p in paths], folder


def _fmt(name: str, value: float) -> str:
    return f"{value:.6g} {_UNITS[name]}".rstrip()


def _report(res, saved, model_path) -> None:
    ci = res.ci95()
    rows = []
    for name, value in res.params.items():
        rel = res.stderr[name] / abs(value) if value else float("nan")
        rows.append((name, f"{_fmt(name, value)}  +- {res.stderr[name]:.3g} ({rel:.2%}), "
                           f"95% CI {ci[name][0]:.6g} .. {ci[name][1]:.6g}"))
    for name, value in res.fixed.items():
        rows.append((name, f"{value:.6g} (fixed, from the model)"))
    rows.append(("fit rms", output.fmt_m(res.fit_rms_m)))
    rows.append(("noise floor", (output.fmt_m(res.noise_floor_m) if res.noise_floor_m else "unknown (no settled holds)")
                 + (f"; quantisation alone {output.fmt_m(res.quantisation_rms_m)}" if res.quantisation_rms_m else "")))
    rig, idm = res.modes["rig"], res.modes["idm"]
    rows.append(("rig mode", f"f_n {rig['f_n_hz']:.2f} Hz, zeta {rig['zeta']:.4f}, omega_n dt {rig['omega_n_dt_rad']:.3f} rad"))
    rows.append(("IDM mode (eq. 2.14-2.16)", f"f_n {idm['f_n_hz']:.2f} Hz, f_d {idm['f_d_hz']:.2f} Hz, zeta {idm['zeta']:.4f}"))
    rows.append(("method", res.method))
    if saved:
        rows.append(("recordings", str(saved)))
    if model_path:
        rows.append(("model file", str(model_path)))
    output.out.print(output.summary_table("identify (output-error fit)", rows))
    th = res.thesis
    if th:
        rel = th["rel_error_vs_refined"]
        pred = th["predicted_from_refined"]
        trows = [
            ("k", f"{th['k']:.6g} N/m ({rel['k']:+.1%} vs refined; predicted {pred['k']:.4g})"),
            ("c", f"{th['c']:.6g} N s/m ({rel['c']:+.0%} vs refined; predicted {pred['c']:.4g})"),
            ("d", f"{th['d']:.6g} m/V ({th['d_source']})"),
            ("rig zeta", f"{th['zeta_rig']:.4f}"),
            ("batch LS", f"k {th['batch_least_squares']['k']:.6g}, c {th['batch_least_squares']['c']:.6g}"),
            ("why", th["why"]),
        ]
        output.out.print(output.summary_table("thesis method (eq. 2.17-2.18, WRLS lambda 0.99)", trows))
    rrows = []
    for r in res.recordings:
        floor = output.fmt_m(r["noise_floor_m"]) if r["noise_floor_m"] else "-"
        rrows.append((r["name"], f"{r['setup']}, {r['samples']} samples, rms {output.fmt_m(r['rms_m'])} "
                                 f"(floor {floor}), drive: {r['drive']}"))
    output.out.print(output.summary_table("recordings", rrows))
    for w in res.warnings:
        output.warn(w)
