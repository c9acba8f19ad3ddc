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
    laser_step = run["per_cycle"]["mean"]
    cam_step = trk["per_step"]
    lz = trk["laser"]
    print(f"{a.seconds:g} s planar run ({a.move}, {cycles} cycles), camera {a.fps:g} fps: {run['camera']['frames']} frames; "
          f"run {t_run:.1f} s, track {t_trk:.1f} s ({1e3 * t_trk / max(1, trk['frames']):.0f} ms a frame incl. start-up)\n")
    print("| per step | laser (rest to rest) | camera (first to last frame) | camera SE |")
    print("|---|---|---|---|")
    print(f"| dx (nm) | {laser_step['dx_m'] * 1e9:.3f} | {cam_step['dx_m'] * 1e9:.3f} | {cam_step['dx_se_m'] * 1e9:.3f} |")
    print(f"| dy (nm) | {laser_step['dy_m'] * 1e9:.3f} | {cam_step['dy_m'] * 1e9:.3f} | {cam_step['dy_se_m'] * 1e9:.3f} |")
    print(f"| dtheta (urad) | {laser_step['dtheta_rad'] * 1e6:.4f} | {math.radians(cam_step['dtheta_deg']) * 1e6:.4f} | "
          f"{math.radians(cam_step['dtheta_se_deg']) * 1e6:.4f} |")
    print(f"\nper frame, camera - laser (exposure mean), {lz['frames']} frames: rms x {lz['rms_m'][0] * 1e9:.2f} nm, "
          f"y {lz['rms_m'][1] * 1e9:.2f} nm, theta {lz['rms_theta_rad'] * 1e6:.3f} urad; worst {lz['worst_in_se']:.2f} SE; "
          f"within 3 SE: {100 * lz['within_3_se']:.0f} %")
    print(json.dumps({"frames": trk["frames"], "laser_step": laser_step, "camera_step": cam_step, "camera_minus_laser": lz,
                      "run_s": t_run, "track_s": t_trk}))


if __name__ == "__main__":
    main()
