"""The camera beside the laser on the thesis' 30 s planar run: do they agree, step by step?

`idmbench run --stage planar --move MOVE --cycles 9000 --camera 10` (30 s of bench time, 300
frames of 1024 x 1024 at 10 fps, rendered by the emulator's camera), then `idmbench track
run.tif --laser run.csv`: per frame the camera's pose against the laser's mean pose over the
exposure, and the per-step dx, dy, dtheta of both. Prints Markdown tables; wall times too.

    python benchmarks/camera_vs_laser.py [--seconds 30] [--fps 10] [--move +y]
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the tree's idmbench, as the commands it runs use


def cli(*args: str) -> tuple[dict, float]:
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "idmbench", *args, "--json"], capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"failed: idmbench {' '.join(args)}\n{r.stderr}")
    return json.loads(r.stdout), time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--fps", type=float, default=10.0)
    ap.add_argument("--move", default="+y")
    a = ap.parse_args()
    cycles = int(round(a.seconds * 300))
    with tempfile.TemporaryDirectory() as tmp:
        rec = Path(tmp) / "run.csv"
        run, t_run = cli("run", "--stage", "planar", "--move", a.move, "--cycles", str(cycles), "--camera", str(a.fps),
                         "--out", str(rec))
        trk, t_trk = cli("track", str(rec.with_suffix(".tif")), "--laser", str(rec))
        # the laser over the same span as the camera: its exposure-mean pose at the first and last frame
        from idmbench.camera.poses import laser_at_frames
        from idmbench.camera.tiff import read_frames
        from idmbench.recording import read_recording

        meta = read_frames(rec.with_suffix(".tif")).frame_meta
        span = laser_at_frames(read_recording(rec, stage="planar"), [meta[0], meta[-1]])[-1]
    cam_step = trk["per_step"]
    c = cam_step["cycles"]
    laser_step = {"dx_m": span[0] / c, "dy_m": span[1] / c, "dtheta_rad": span[2] / c}
    rest_step = run["per_cycle"]["mean"]
    lz = trk["laser"]
    print(f"{a.seconds:g} s planar run ({a.move}, {cycles} cycles), camera {a.fps:g} fps: {run['camera']['frames']} frames; "
          f"run {t_run:.1f} s, track {t_trk:.1f} s ({1e3 * t_trk / max(1, trk['frames']):.0f} ms a frame incl. start-up)\n")
    print(f"per step over the {c:g} cycles between the first and the last frame (the laser: its mean pose over\n"
          "the same two exposures; beside it the laser's rest-to-rest mean of the run, after its first cycle):\n")
    print("| per step | camera | camera SE | laser, same span | laser, rest to rest |")
    print("|---|---|---|---|---|")
    for key, unit, scale, se_key in (("dx_m", "dx (nm)", 1e9, "dx_se_m"), ("dy_m", "dy (nm)", 1e9, "dy_se_m")):
        print(f"| {unit} | {cam_step[key] * scale:.4f} | {cam_step[se_key] * scale:.4f} | {laser_step[key] * scale:.4f} | "
              f"{rest_step[key] * scale:.4f} |")
    print(f"| dtheta (urad) | {math.radians(cam_step['dtheta_deg']) * 1e6:.5f} | {math.radians(cam_step['dtheta_se_deg']) * 1e6:.5f} | "
          f"{laser_step['dtheta_rad'] * 1e6:.5f} | {rest_step['dtheta_rad'] * 1e6:.5f} |")
    print(f"\nper frame, camera - laser (exposure mean), {lz['frames']} frames: rms x {lz['rms_m'][0] * 1e9:.2f} nm, "
          f"y {lz['rms_m'][1] * 1e9:.2f} nm, theta {lz['rms_theta_rad'] * 1e6:.3f} urad; worst {lz['worst_in_se']:.2f} SE; "
          f"within 3 SE: {100 * lz['within_3_se']:.0f} %")
    print(json.dumps({"frames": trk["frames"], "laser_step": laser_step, "laser_rest_step": rest_step,
                      "camera_step": cam_step, "camera_minus_laser": lz,
                      "run_s": t_run, "track_s": t_trk}))


if __name__ == "__main__":
    main()
