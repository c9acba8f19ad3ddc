"""The camera on a planar run: frames beside the laser, tracked, agreeing with the laser."""

import json

import numpy as np

from conftest import run_cli
from idmbench.camera.beside import expected_frames
from idmbench.camera.tiff import read_frames
from idmbench.recording import read_recording


def test_camera_frames_beside_a_planar_run_agree_with_the_laser(tmp_path):
    rec_path = tmp_path / "run.csv"
    # actuator 1 alone: the plate moves along +x and turns clockwise, both seen by the camera
    r = run_cli("run", "--stage", "planar", "--ch", "1:sawtooth", "--cycles", "60", "--camera", "50",
                "--out", rec_path, "--json")
    assert r.returncode == 0, r.stderr
    obj = json.loads(r.stdout)
    cam = obj["camera"]
    rec = read_recording(rec_path, stage="planar")
    assert cam["frames"] == expected_frames(len(rec), cam["every_ticks"], cam["exposure_ticks"]) == 10
    stack = read_frames(cam["out"])
    assert len(stack) == 10 and stack.pixel_size_m == 10e-6
    ticks = [m["tick"] for m in stack.frame_meta]
    assert ticks == [400 * k for k in range(10)] and all(m["exposure_ticks"] == 200 for m in stack.frame_meta)
    poses_csv = tmp_path / "poses.csv"
    r = run_cli("track", cam["out"], "--out", poses_csv, "--json")
    assert r.returncode == 0, r.stderr
    tracked = json.loads(r.stdout)
    assert tracked["ok_frames"] == 10
    # the laser's mean pose over each exposure (the camera integrates the motion over it)
    laser = np.array([rec.pose[t : t + 200].mean(axis=0) for t in ticks])
    d_laser = laser[-1] - laser[0]
    t = tracked["total"]
    d_cam = np.array([t["dx_m"], t["dy_m"], np.radians(t["dtheta_deg"])])
    se = np.array([t["dx_se_m"], t["dy_se_m"], np.radians(t["dtheta_se_deg"])])
    assert d_laser[0] > 30e-6 and d_laser[2] < -5e-4  # it moved and turned enough to matter
    count = 4.9e-9  # one laser count, on top of the camera's stated uncertainty
    assert np.all(np.abs(d_cam - d_laser) <= 3 * se + np.array([count, count, count / 0.08])), (d_cam, d_laser, se)
    # per step, over the cycles the frames span
    spanned = (ticks[-1] - ticks[0]) / 20000 * 300
    assert abs(tracked["per_step"]["dx_m"] - d_laser[0] / spanned) <= 3 * se[0] / spanned + 1e-10


def test_track_compares_with_and_overlays_the_laser(tmp_path):
    rec_path = tmp_path / "run.csv"
    r = run_cli("run", "--stage", "planar", "--move", "cw", "--cycles", "30", "--camera", "100", "--out", rec_path)
    assert r.returncode == 0, r.stderr
    plot = tmp_path / "overlay.png"
    r = run_cli("track", tmp_path / "run.tif", "--laser", rec_path, "--plot", plot, "--json")
    assert r.returncode == 0, r.stderr
    laser = json.loads(r.stdout)["laser"]
    assert laser["frames"] == 9 and laser["within_3_se"] == 1.0 and laser["rms_theta_rad"] < 2e-6
    assert plot.stat().st_size > 10_000
    r = run_cli("track", tmp_path / "run.tif", "--laser", tmp_path / "missing.csv")
    assert r.returncode == 1 and "no such file" in r.stderr and "Traceback" not in r.stderr
