"""``idmbench track``: the plate's x, y, theta from camera frames, sub-pixel."""

from __future__ import annotations

import click

from idmbench.cli import output
from idmbench.errors import ConfigError, TrackingError


def _centre(value: str | None) -> tuple[float, float] | None:
    if value is None:
        return None
    try:
        x, y = (float(v) for v in value.split(","))
    except ValueError:
        raise ConfigError(f"--centre-px: expected X,Y in pixels (column,row), got {value!r}") from None
    return x, y


@click.command()
@click.argument("frames", type=click.Path())
@click.option("--pixel-size-um", type=float, default=None, help="Object-space pixel size (um); default from the frames' metadata.")
@click.option("--centre-px", default=None, metavar="X,Y", help="Tracked point in the first frame (column,row); default the centre pixel.")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON summary on stdout.")
@click.option("--out", "out_file", type=click.Path(dir_okay=False), default=None, help="Poses CSV file.")
@click.option("--plot", "plot_file", type=click.Path(dir_okay=False), default=None, help="Plot file (.png, .svg, .pdf).")
@click.option("--laser", "laser_file", type=click.Path(dir_okay=False), default=None,
              help="The planar recording taken beside the frames: compare with and overlay the laser's x, y, theta.")
def track(frames, pixel_size_um, centre_px, as_json, out_file, plot_file, laser_file):
    """Track the plate in FRAMES (a multi-page TIFF, or a folder of TIFF/PNG frames sorted by name).

    Per frame: displacement of the tracked point and rotation about it relative to the first
    frame (x right, y up the image, theta counter-clockwise), with standard errors and an ok flag.
    """
    from idmbench.api.analysis import track as track_frames

    if pixel_size_um is not None and not pixel_size_um > 0:
        raise ConfigError(f"--pixel-size-um: must be > 0, got {pixel_size_um}")
    with output.progress(not as_json) as prog:
        task = prog.add_task("tracking", total=None)
        result = track_frames(frames, pixel_size_um=pixel_size_um, centre_px=_centre(centre_px), out=out_file,
                              plot=plot_file, laser=laser_file,
                              progress=lambda done, total, what: prog.update(task, completed=done, total=total))
    summ = result.as_dict()
    for path in (out_file, plot_file):
        if path:
            output.err.print(f"wrote {path}")
    if as_json:
        output.print_json(summ)
    else:
        _print_table(summ)
    if summ["failed"]:
        f = summ["failed"]
        shown = ", ".join(f"{x['frame']} ({x['reason']})" for x in f[:5]) + (" ..." if len(f) > 5 else "")
        raise TrackingError(f"{len(f)} of {summ['frames']} frames could not be tracked (ok=0 in the output): {shown}",
                            tuple(x["frame"] for x in f))


def _print_table(s: dict) -> None:
    rows = [("frames", f"{s['frames']} ({s['ok_frames']} ok)"), ("pixel size", output.fmt_m(s["pixel_size_m"]))]
    if "total" in s:
        t = s["total"]
        rows += [("total dx", f"{output.fmt_m(t['dx_m'])} +- {output.fmt_m(t['dx_se_m'])}"),
                 ("total dy", f"{output.fmt_m(t['dy_m'])} +- {output.fmt_m(t['dy_se_m'])}"),
                 ("total dtheta", f"{t['dtheta_deg'] * 1e3:.4f} mdeg +- {t['dtheta_se_deg'] * 1e3:.4f}")]
    if "laser" in s and s["laser"].get("frames"):
        lz = s["laser"]
        rows += [("camera - laser", f"rms x {output.fmt_m(lz['rms_m'][0])}, y {output.fmt_m(lz['rms_m'][1])}, "
                                    f"theta {lz['rms_theta_rad'] * 1e6:.3f} urad; worst {lz['worst_in_se']:.2f} SE")]
    if "per_step" in s:
        p = s["per_step"]
        rows += [("per step dx", output.fmt_m(p["dx_m"])), ("per step dy", output.fmt_m(p["dy_m"])),
                 ("per step dtheta", f"{p['dtheta_deg'] * 1e3:.5f} mdeg")]
    output.out.print(output.summary_table("camera track", rows))
