"""``idmbench plot``: time-position graph of one or more recordings."""

from __future__ import annotations

import click

from idmbench.cli import output
from idmbench.errors import ConfigError
from idmbench.plotting import check_plot_path, plot_planar, plot_recordings
from idmbench.recording import read_recording


@click.command()
@click.argument("recordings", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option("--out", "out_file", required=True, type=click.Path(dir_okay=False), help="Figure file (.png, .svg, .pdf).")
@click.option("--title", default=None, help="Figure title.")
def plot(recordings, out_file, title):
    """Plot position over time (drive voltage on a second axis), recordings overlaid; planar
    recordings as the x-y path and x, y, theta over time."""
    check_plot_path(out_file)
    recs = [read_recording(p, stage=None) for p in recordings]
    stages = {r.stage for r in recs}
    if len(stages) > 1:
        raise ConfigError("cannot overlay linear and planar recordings in one plot")
    path = (plot_planar if stages == {"planar"} else plot_recordings)(recs, out_file, title)
    output.err.print(f"wrote {path}")
