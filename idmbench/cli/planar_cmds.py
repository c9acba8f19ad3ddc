"""``idmbench balance``: the channel voltages for pure planar motion in a direction, verified by a run."""

from __future__ import annotations

import click

from idmbench.cli import output
from idmbench.errors import ConfigError

DIRECTION_ALIASES = {"+x": 0.0, "x": 0.0, "+y": 90.0, "y": 90.0, "-x": 180.0, "-y": 270.0}


def parse_direction(text: str) -> float:
    """``+x``, ``-y``, ``45``, ``45deg`` -> degrees CCW from +x; ConfigError otherwise."""
    key = text.strip().lower()
    if key in DIRECTION_ALIASES:
        return DIRECTION_ALIASES[key]
    try:
        return float(key.removesuffix("deg")) % 360.0
    except ValueError:
        raise ConfigError(f"direction {text!r}: give degrees CCW from +x (e.g. 0, 45, 90) or +x, -x, +y, -y") from None


@click.command()
@click.argument("direction")
@click.option("--amp", "amp_v", type=float, default=100.0, show_default=True, help="Amplitude of the leading channel, V.")
@click.option("--freq", "freq_hz", type=float, default=300.0, show_default=True, help="Sawtooth frequency, Hz.")
@click.option("--duty", type=float, default=0.95, show_default=True, help="Forward duty (backward channels use 1 - duty).")
@click.option("--cycles", type=click.IntRange(4, 2000), default=16, show_default=True, help="Cycles of each trial run.")
@click.option("--verify-cycles", type=click.IntRange(2, 100000), default=100, show_default=True, help="Cycles of the verifying run.")
@click.option("--model", "on_model", is_flag=True, help="Balance on the host's model instead of the bench.")
@click.option("--device", "device_file", type=click.Path(dir_okay=False), default=None, help="Planar device profile (emulator / model).")
@click.option("--port", default=None, help="Device port or pyserial URL. Default: start the emulator.")
@click.option("--out", "out_file", type=click.Path(dir_okay=False), default=None, help="Recording of the verifying run (CSV).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of the table.")
def balance(direction, amp_v, freq_hz, duty, cycles, verify_cycles, on_model, device_file, port, out_file, as_json):
    """Find the channel voltages that move the planar stage along DIRECTION without rotating it.

    DIRECTION: degrees counter-clockwise from +x, or +x, -x, +y, -y. Pure +x needs all three
    actuators; the six pair directions (30, 90, ... 330) need two, balanced against each other.
    """
    from idmbench.experiment.balance import balance as solve
    from idmbench.experiment.balance import signed_spec
    from idmbench.experiment.bench import RunRequest, open_bench, planar_profile, simulate_request
    from idmbench.model.constants import FS_HZ

    angle = parse_direction(direction)
    if not (0 < amp_v <= 100 and 0 < freq_hz <= 5000 and 0.5 < duty < 1):
        raise ConfigError("--amp must be in (0, 100] V, --freq in (0, 5000] Hz, --duty in (0.5, 1) (the forward duty)")
    profile = planar_profile(device_file)
    if on_model and port:
        raise ConfigError("--model and --port exclude each other")

    def request(spec, out=None):
        return RunRequest.for_planar(spec, device_file=device_file, out=out, plot=None)

    def verify_spec(result):
        return signed_spec(result.amps_v, freq_hz=freq_hz, duty=duty, cycles=verify_cycles, hold_s=0.005)

    if on_model:
        from idmbench.experiment.planar_summary import summarize_planar
        from idmbench.experiment.simulate import simulate_planar_run

        def evaluate(spec):
            return summarize_planar(simulate_planar_run(profile, spec)[2], spec, FS_HZ).step_mean

        result = solve(evaluate, profile.planar, angle, max_amp_v=amp_v, freq_hz=freq_hz, duty=duty, cycles=cycles)
        verified = simulate_request(request(verify_spec(result), out_file))
    else:
        with output.status("balancing on the bench", enabled=not as_json):
            with open_bench(port=port, device_file=device_file, stage="planar") as bench:
                result = solve(lambda spec: bench.run(request(spec)).summary.step_mean, profile.planar, angle,
                               max_amp_v=amp_v, freq_hz=freq_hz, duty=duty, cycles=cycles)
                verified = bench.run(request(verify_spec(result), out_file))
    obj = {**result.as_dict(), "verified": verified.as_json(), "on": "model" if on_model else "bench"}
    if as_json:
        output.print_json(obj)
        return
    _table(obj)


def _table(obj: dict) -> None:
    def motion(m: dict) -> str:
        head = "-" if m["heading_deg"] is None else f"{m['heading_deg']:.2f} deg"
        return (f"along {output.fmt_m(m['along_m'])}, across {output.fmt_m(m['across_m'])}, "
                f"dtheta {m['dtheta_deg'] * 1e3:.3g} mdeg, heading {head}")

    amps = ", ".join(f"{s} {abs(a):.2f} V" if s != "off" else "off" for s, a in zip(obj["senses"], obj["amps_v"]))
    v = obj["verified"]["per_cycle"]["mean"]
    rows = [
        ("direction", f"{obj['direction_deg']:g} deg CCW from +x (on the {obj['on']})"),
        ("channels 1, 2, 3", amps),
        ("per cycle, balanced", motion(obj["per_cycle"])),
        ("per cycle, unbalanced start", motion(obj["start_per_cycle"])),
        ("verifying run", f"dx {output.fmt_m(v['dx_m'])}, dy {output.fmt_m(v['dy_m'])}, dtheta {v['dtheta_deg'] * 1e3:.3g} mdeg "
                          f"per cycle over {obj['verified']['cycles']} cycles, heading {obj['verified']['direction_deg']:.2f} deg"),
        ("trial runs", str(obj["evaluations"])),
        ("recording", obj["verified"]["out"] or "-"),
    ]
    output.out.print(output.summary_table("balance", rows))


@click.group()
def thesis() -> None:
    """Reproduce the source thesis' experiments and write a report."""


@thesis.command("planar")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default="reports/thesis-planar", show_default=True,
              help="Folder for report.md, report.json and the figures.")
@click.option("--device", "device_file", type=click.Path(dir_okay=False), default=None, help="Planar device profile.")
@click.option("--bench", "on_bench", is_flag=True, help="Run on the bench (the emulator unless --port) instead of the host model.")
@click.option("--port", default=None, help="With --bench: device port or pyserial URL.")
@click.option("--long-s", type=click.FloatRange(0.05, 600), default=30.0, show_default=True,
              help="Length of the long runs of Fig. 3.4-3.6, s (the thesis: 30 s).")
@click.option("--gap-fit", "gap_fit", is_flag=True,
              help="Add the section fitting effect sizes to the thesis' measured steps (a few minutes on the model).")
@click.option("--json", "as_json", is_flag=True, help="Print the report as one JSON object.")
def thesis_planar(out_dir, device_file, on_bench, port, long_s, gap_fit, as_json):
    """The thesis' 2-D programme: Fig. 3.4-3.6, experiments 1-3, six directions, rotation sweeps."""
    import tempfile
    from pathlib import Path

    from idmbench.experiment.bench import RunRequest, open_bench, planar_profile
    from idmbench.experiment.thesis_planar import run_programme, write_report
    from idmbench.recording import read_recording

    if port and not on_bench:
        raise ConfigError("--port needs --bench")
    profile = planar_profile(device_file)
    out = Path(out_dir)
    if on_bench:
        with tempfile.TemporaryDirectory() as tmp, output.status("running the programme on the bench", enabled=not as_json):
            with open_bench(port=port, device_file=device_file, stage="planar") as bench:
                def runner(spec):
                    path = Path(tmp) / "run.csv"
                    bench.run(RunRequest.for_planar(spec, device_file=device_file, out=path, plot=None))
                    return read_recording(path, stage="planar").pose

                rep, long = run_programme(runner, long_s=long_s)
        source = f"bench {bench.url}"
    else:
        from idmbench.experiment.simulate import simulate_planar_run

        with output.status("running the programme on the model", enabled=not as_json):
            rep, long = run_programme(lambda spec: simulate_planar_run(profile, spec)[2], long_s=long_s)
        source = f"host model, {profile.source}"
    gap = None
    if gap_fit:
        from idmbench.diagnose.planar_gap import gap_fits

        with output.status("fitting effect sizes to the thesis' steps", enabled=not as_json):
            gap = gap_fits(profile.planar)
    path = write_report(rep, long, out, source, gap)
    if as_json:
        output.print_json({**rep.as_dict(), **({"gap": gap} if gap else {}), "report": str(path)})
        return
    rows = [(r.name, f"model {r.model[1] * 1e6:+.3f} um y, {r.model[2] * 1e3:+.4f} mdeg") for r in rep.rows]
    output.out.print(output.summary_table(f"thesis planar -> {path}", rows))
