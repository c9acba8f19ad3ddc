"""Accuracy and speed of the camera tracker on emulated frames with known poses (not a test).

    python benchmarks/camera_accuracy.py [--repeats 3] [--targets thesis,speckle] [--no-ecc] [--blur-px 1.0]

Frames: the default camera (1024 x 1024, 10 um/px, optics blur sigma 1 px, 20,000 e- full well,
10 e- read noise, 12 bit, thesis target unless stated). Each repeat renders a fresh noisy frame
at rest, then:

* sub-pixel shifts: dx = dy = 0, 0.05, ..., 1.00 px (21 sub-pixel phases), no rotation;
* rotations: theta = 0, 0.5, ..., 10 deg about the plate centre, with a drift of 0.37 px/frame in x;

each tracked as one sequence against the frame at rest. Reported: rms error, the worst
|bias| over the sub-pixel phases (mean error per phase over the repeats, x and y), the ratio of
the rms error to the stated standard error, the per-frame time (median) and, as a yardstick
measured in the same run, the time of one 1024 x 1024 float32 FFT (numpy).

Also on the same sub-pixel frames: the thesis' method (the central grid lines located to whole
pixels at two places each, the pose from those positions) and OpenCV's findTransformECC
(MOTION_EUCLIDEAN, seeded at the identity; it raises on non-convergence, counted as failures).
Targets (issue 10): translation <= 0.02 px rms with |bias| <= 0.01 px at every phase, rotation
<= 2e-4 deg rms, <= 50 ms per 1024 x 1024 frame on one core.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from idmbench.camera.track import Tracker  # noqa: E402
from idmbench.model.camera import CameraConfig, expose, irradiance  # noqa: E402

PHASES = np.round(np.arange(0, 1.0001, 0.05), 2)
ROT_DEG = np.round(np.arange(0, 10.0001, 0.5), 2)


def _frames(c: CameraConfig, poses_px, rng):
    px = c.pixel_size_m
    return [expose(c, irradiance(c, np.array([[p[0] * px, p[1] * px, p[2]]])), rng) for p in poses_px]


def _track(frames):
    t = Tracker(frames[0])
    out, times = [], []
    for f in frames:
        t0 = time.perf_counter()
        out.append(t.track(f))
        times.append(time.perf_counter() - t0)
    return out, times[1:]


def thesis_whole_pixel(img: np.ndarray, centre, theta_hint: float, arm: int = 300, window: int = 12):
    """The thesis' reading of a picture: the central horizontal and vertical grid lines located to
    whole pixels at two places each, ``arm`` px either side of the centre (a line's centre = the
    midpoint of its first and last pixel darker than half way between paper and ink); the plate
    centre from their mid-points, the rotation from their slopes. ``theta_hint`` (the true angle)
    only places the search windows, generously."""
    cu, cv = centre

    def centre_of_line(profile: np.ndarray, lo: int) -> float:
        dark = np.nonzero(profile < 0.5 * (profile.max() + profile.min()))[0]
        return lo + 0.5 * (dark[0] + dark[-1])

    h_rows, v_cols = [], []
    for side in (-arm, arm):
        col = int(round(cu + side))
        lo = int(round(cv - side * math.tan(theta_hint))) - window
        h_rows.append(centre_of_line(img[lo:lo + 2 * window + 1, col].astype(float), lo))
        row = int(round(cv + side))
        lo = int(round(cu + side * math.tan(theta_hint))) - window
        v_cols.append(centre_of_line(img[row, lo:lo + 2 * window + 1].astype(float), lo))
    y = -(0.5 * (h_rows[0] + h_rows[1]) - cv)
    x = 0.5 * (v_cols[0] + v_cols[1]) - cu
    th_h = math.atan2(-(h_rows[1] - h_rows[0]), 2 * arm)
    th_v = math.atan2(v_cols[1] - v_cols[0], 2 * arm)
    return x, y, 0.5 * (th_h + th_v)


def ecc(ref: np.ndarray, img: np.ndarray, centre):
    """OpenCV ECC, Euclidean; returns (x, y, theta) of the centre point or None when it raises."""
    import cv2

    warp = np.eye(2, 3, dtype=np.float32)
    try:
        _, warp = cv2.findTransformECC(ref.astype(np.float32), img.astype(np.float32), warp,
                                       cv2.MOTION_EUCLIDEAN, (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-7),
                                       None, 5)
    except cv2.error:
        return None
    cu, cv = centre
    u = warp[0, 0] * cu + warp[0, 1] * cv + warp[0, 2]
    v = warp[1, 0] * cu + warp[1, 1] * cv + warp[1, 2]
    return u - cu, -(v - cv), -math.atan2(warp[1, 0], warp[0, 0])


def fft_reference_s(repeats: int = 5) -> float:
    a = np.random.default_rng(0).random((1024, 1024)).astype(np.float32)
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        np.fft.rfft2(a)
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def run(target: str, repeats: int, do_ecc: bool, blur_px: float = 1.0) -> dict:
    c = CameraConfig(target=target, blur_sigma_px=blur_px)
    centre = c.centre
    rng = np.random.default_rng(2026)
    shift_err, shift_se, times = [], [], []
    thesis_err, ecc_err, ecc_fail = [], [], 0
    rot_err, rot_terr, rot_se, thesis_rot = [], [], [], []
    for rep in range(repeats):
        poses = [(0.0, 0.0, 0.0)] + [(p, p, 0.0) for p in PHASES]
        frames = _frames(c, poses, rng)
        res, ts = _track(frames)
        times += ts
        shift_err.append([(r.x_px - p[0], r.y_px - p[1]) if r.ok else (np.nan, np.nan) for r, p in zip(res[1:], poses[1:])])
        shift_se.append([(r.x_se_px, r.y_se_px) for r in res[1:]])
        if target == "thesis":
            base = thesis_whole_pixel(frames[0], centre, 0.0)
            thesis_err.append([(tw[0] - base[0] - p[0], tw[1] - base[1] - p[1])
                               for tw, p in ((thesis_whole_pixel(f, centre, 0.0), p) for f, p in zip(frames[1:], poses[1:]))])
        if do_ecc and rep == 0:
            for f, p in zip(frames[1:], poses[1:]):
                e = ecc(frames[0], f, centre)
                if e is None:
                    ecc_fail += 1
                else:
                    ecc_err.append((e[0] - p[0], e[1] - p[1]))
        rposes = [(0.0, 0.0, 0.0)] + [(0.37 * i, 0.0, math.radians(d)) for i, d in enumerate(ROT_DEG, start=1)]
        frames = _frames(c, rposes, rng)
        res, ts = _track(frames)
        times += ts
        if target == "thesis":
            base = thesis_whole_pixel(frames[0], centre, 0.0)
            for f, p in zip(frames[1:], rposes[1:]):
                if abs(p[2]) <= math.radians(5):  # beyond, the next radial line enters its windows
                    thesis_rot.append(math.degrees(thesis_whole_pixel(f, centre, p[2])[2] - base[2] - p[2]))
        for r, p in zip(res[1:], rposes[1:]):
            rot_err.append(math.degrees(r.theta_rad - p[2]) if r.ok else np.nan)
            rot_terr.append(math.hypot(r.x_px - p[0], r.y_px - p[1]) if r.ok else np.nan)
            rot_se.append(math.degrees(r.theta_se_rad))
    e = np.array(shift_err)  # (repeats, phases, 2)
    se = np.array(shift_se)
    bias = np.nanmean(e, axis=0)  # per phase, x and y
    out = {
        "target": target,
        "failed_frames": int(np.isnan(e).any(axis=2).sum() + np.isnan(rot_err).sum()),
        "shift_rms_px": float(np.sqrt(np.nanmean(e**2))),
        "shift_worst_bias_px": float(np.nanmax(np.abs(bias))),
        "shift_rms_over_se": float(np.sqrt(np.nanmean(e**2)) / np.nanmean(se)),
        "rot_rms_deg": float(np.sqrt(np.nanmean(np.square(rot_err)))),
        "rot_translation_rms_px": float(np.sqrt(np.nanmean(np.square(rot_terr)))),
        "rot_rms_over_se": float(np.sqrt(np.nanmean(np.square(rot_err))) / np.nanmean(rot_se)),
        "frame_ms_median": 1e3 * statistics.median(times),
        "bias_by_phase": {f"{p:.2f}": [float(b[0]), float(b[1])] for p, b in zip(PHASES, bias)},
    }
    if thesis_err:
        te = np.array(thesis_err)
        out["thesis_rms_px"] = float(np.sqrt(np.mean(te**2)))
        out["thesis_worst_bias_px"] = float(np.max(np.abs(te.mean(axis=0))))
        out["thesis_rot_rms_deg"] = float(np.sqrt(np.mean(np.square(thesis_rot))))
    if do_ecc:
        ee = np.array(ecc_err) if ecc_err else np.full((1, 2), np.nan)
        out["ecc_rms_px"] = float(np.sqrt(np.mean(ee**2)))
        out["ecc_worst_err_px"] = float(np.max(np.abs(ee)))
        out["ecc_failures"] = ecc_fail
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--targets", default="thesis,speckle")
    ap.add_argument("--no-ecc", action="store_true")
    ap.add_argument("--blur-px", type=float, default=1.0, help="optics blur sigma (px) of the camera")
    args = ap.parse_args()
    fft_before = fft_reference_s()
    results = [run(t, args.repeats, not args.no_ecc, args.blur_px) for t in args.targets.split(",")]
    fft_after = fft_reference_s()
    fft_ms = 1e3 * statistics.median([fft_before, fft_after])

    print(f"## Camera tracking accuracy ({args.repeats} repeats, 1024 x 1024, default camera, optics blur {args.blur_px:g} px)\n")
    print("| target | method | translation rms (px) | worst bias over phases (px) | rotation rms (deg) | rms / stated SE | ms per frame |")
    print("|---|---|---|---|---|---|---|")
    for r in results:
        print(f"| {r['target']} | IC-GN (ours) | {r['shift_rms_px']:.4f} | {r['shift_worst_bias_px']:.4f} | "
              f"{r['rot_rms_deg']:.2e} | {r['shift_rms_over_se']:.1f} (x, y), {r['rot_rms_over_se']:.1f} (theta) | "
              f"{r['frame_ms_median']:.0f} ({r['frame_ms_median'] / fft_ms:.1f} x FFT) |")
        if "thesis_rms_px" in r:
            print(f"| {r['target']} | thesis: lines to whole pixels | {r['thesis_rms_px']:.4f} | "
                  f"{r['thesis_worst_bias_px']:.4f} | {r['thesis_rot_rms_deg']:.2e} (0..5 deg) | - | - |")
        if "ecc_rms_px" in r:
            print(f"| {r['target']} | OpenCV ECC (Euclidean, 1 repeat) | {r['ecc_rms_px']:.4f} | "
                  f"max error {r['ecc_worst_err_px']:.4f} | - | - | - ({r['ecc_failures']} raised) |")
    print(f"\ntargets: translation <= 0.02 px rms, |bias| <= 0.01 px at every phase, rotation <= 2e-4 deg rms, "
          f"<= 50 ms per frame; one 1024 x 1024 float32 FFT took {fft_ms:.1f} ms in this run")
    for r in results:
        print(f"\n### bias per sub-pixel phase, {r['target']} (mean error over repeats, px)\n")
        print("| phase (px) | " + " | ".join(r["bias_by_phase"]) + " |")
        print("|---|" + "---|" * len(r["bias_by_phase"]))
        print("| x | " + " | ".join(f"{b[0]:+.4f}" for b in r["bias_by_phase"].values()) + " |")
        print("| y | " + " | ".join(f"{b[1]:+.4f}" for b in r["bias_by_phase"].values()) + " |")
        print(f"\nrotation sweep 0..10 deg: translation rms {r['rot_translation_rms_px']:.4f} px; failed frames: {r['failed_frames']}")
    print()
    print(json.dumps({"fft_ms": fft_ms, "results": results}))


if __name__ == "__main__":
    main()
