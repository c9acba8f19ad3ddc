"""``idmbench track``: the plate's x, y, theta from camera frames, sub-pixel."""

from __future__ import annotations

import click

from idmbench.cli import output
from idmbench.errors import CameraError, ConfigError, TrackingError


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
    from idmbench.camera.poses import compare_with_laser, laser_at_frames, plot_poses, pose_rows, summary, write_poses_csv
    from idmbench.camera.tiff import read_frames
    from idmbench.camera.track import Tracker

    centre = _centre(centre_px)
    if plot_file:
        from idmbench.plotting import check_plot_path

        check_plot_path(plot_file)
    if pixel_size_um is not None and not pixel_size_um > 0:
        raise ConfigError(f"--pixel-size-um: must be > 0, got {pixel_size_um}")
    laser_rec = None
    if laser_file:
        from idmbench.recording import read_recording

        laser_rec = read_recording(laser_file, stage="planar")
    stack = read_frames(frames)
    if len(stack) == 0:
        raise CameraError(f"{frames}: no frames")
    px = pixel_size_um * 1e-6 if pixel_size_um is not None else stack.pixel_size_m
    if px is None:
        raise CameraError(f"{frames}: pixel size unknown (the frames carry none): give --pixel-size-um")
    shape0 = stack.images[0].shape
    for i, img in enumerate(stack.images):
        if img.ndim not in (2, 3) or img.shape[:2] != shape0[:2]:
            raise CameraError(f"{stack.names[i]}: frame size {img.shape[1::-1]} differs from the first frame's "
                              f"{shape0[1::-1]} (mixed sizes)")
    if centre is not None and not (0 <= centre[0] <= shape0[1] - 1 and 0 <= centre[1] <= shape0[0] - 1):
        raise ConfigError(f"--centre-px: {centre_px} is outside the {shape0[1]} x {shape0[0]} frame")
    try:
        tracker = Tracker(stack.images[0], centre_px=centre)
    except TrackingError as exc:
        raise TrackingError(f"{stack.names[0]}: {exc}".replace("frame 0: ", "")) from None
    poses = []
    with output.progress(not as_json) as prog:
        task = prog.add_task("tracking", total=len(stack))
        for img in stack.images:
            poses.append(tracker.track(img))
            prog.advance(task)
    times = [m.get("t_s") for m in stack.frame_meta]
    rows = pose_rows(poses, px, times)
    cycles = stack.run_meta.get("cycles")
    freq = stack.run_meta.get("freq_hz")
    summ = summary(rows, stack.names, float(cycles) if cycles else None, px, float(freq) if freq else None)
    laser = None
    if laser_rec is not None:
        if any("tick" not in m for m in stack.frame_meta):
            raise CameraError(f"{frames}: --laser needs frames with tick metadata (frames of idmbench run --camera)")
        laser = laser_at_frames(laser_rec, stack.frame_meta)
        summ["laser"] = compare_with_laser(rows, laser)
    if out_file:
        meta = {"source": "idmbench track", "frames_source": stack.source, "pixel_size_m": px,
                "centre_px": "%g,%g" % tracker.centre, "frames": len(rows), "failed": len(summ["failed"]),
                "convention": "x right, y up the image, theta counter-clockwise; pose of the tracked point relative to frame 0"}
        if cycles:
            meta["cycles"] = cycles
        path = write_poses_csv(out_file, rows, meta)
        output.err.print(f"wrote {path}")
    if plot_file:
        output.err.print(f"wrote {plot_poses(rows, plot_file, laser=laser)}")
    if as_json:
        output.print_json(summ)
    else:
        _print_table(summ)
    if summ["failed"]:
        f = summ["failed"]
        shown = ", ".join(f"{x['frame']} ({x['reason']})" for x in f[:5]) + (" ..." if len(f) > 5 else "")
        raise TrackingError(f"{len(f)} of {len(rows)} frames could not be tracked (ok=0 in the output): {shown}",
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
