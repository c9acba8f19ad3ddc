"""Camera: the emulated camera, the tracker (against our renderer and an independent one), TIFF, CLI."""

import json
import math

import numpy as np
import pytest

from idmbench.camera.tiff import FrameStackWriter, read_frames
from idmbench.camera.track import Tracker, coarse_translation, track_frames
from idmbench.model.camera import CameraConfig, FrameCollector, expose, irradiance, render_frame

PX = 10e-6
SMALL = dict(width=256, height=256, grid_pitch_m=0.8e-3, line_width_m=60e-6, radial_step_deg=15.0)


def _track_pair(c, pose, rng=None, noise=True):
    """Track frame 1 at pose (x_px, y_px, theta_rad) against frame 0 at rest."""
    p = np.array([[pose[0] * PX, pose[1] * PX, pose[2]]])
    if noise:
        f0, f1 = render_frame(c, np.zeros((1, 3)), rng), render_frame(c, p, rng)
    else:
        f0, f1 = irradiance(c, np.zeros((1, 3))), irradiance(c, p)
    t = Tracker(f0)
    t.track(f0)
    return t.track(f1)


# ---------------------------------------------------------------------------------------- config


def test_config_from_dict_names_bad_keys():
    c = CameraConfig.from_dict({"width": 640, "height": 480, "bit_depth": 8, "trigger_ticks": [0, 500]})
    assert (c.width, c.height, c.bit_depth, c.every_ticks, c.trigger_ticks) == (640, 480, 8, None, (0, 500))
    assert c.gain_dn_per_e == pytest.approx(255 / c.full_well_e)
    with pytest.raises(ValueError, match=r"\[camera\] zoom: unknown key"):
        CameraConfig.from_dict({"zoom": 2})
    with pytest.raises(ValueError, match=r"\[camera\] bit_depth"):
        CameraConfig.from_dict({"bit_depth": 10})
    with pytest.raises(ValueError, match=r"\[camera\] width: must be an integer"):
        CameraConfig.from_dict({"width": 10.5})
    with pytest.raises(ValueError, match=r"\[camera\] target"):
        CameraConfig.from_dict({"target": "checkerboard"})
    with pytest.raises(ValueError, match=r"\[camera\] centre_px"):
        CameraConfig.from_dict({"centre_px": [1]})


def test_sensor_levels_and_bit_depth():
    rng = np.random.default_rng(0)
    for bits in (8, 12):
        c = CameraConfig(bit_depth=bits, **SMALL)
        img = render_frame(c, np.zeros((1, 3)), rng)
        assert img.dtype == np.uint16 and img.shape == (256, 256) and img.max() <= (1 << bits) - 1
        # paper at white_level of the full well, full well = full scale
        assert np.percentile(img, 90) == pytest.approx(c.white_level * c.max_dn, rel=0.03)
    # shot noise: the variance of a flat field in electrons is its mean
    c = CameraConfig(read_noise_e=0.0, gain=1.0, bit_depth=12, full_well_e=4000, **SMALL)
    flat = expose(c, np.full((256, 256), 1000.0), rng).astype(float)
    assert flat.var() == pytest.approx(1000, rel=0.05)


def test_subpixel_motion_changes_the_image_smoothly():
    c = CameraConfig(**SMALL)
    a = irradiance(c, np.zeros((1, 3)))
    steps = [np.abs(irradiance(c, np.array([[d * PX, 0, 0]])) - a).sum() for d in (0.01, 0.02, 0.04)]
    assert steps[0] > 0
    assert steps[1] / steps[0] == pytest.approx(2, rel=0.05) and steps[2] / steps[0] == pytest.approx(4, rel=0.05)
    # motion blur: the mean of the irradiance over the pose samples
    two = irradiance(c, np.array([[0, 0, 0], [1 * PX, 0, 0]]))
    np.testing.assert_allclose(two, 0.5 * (a + irradiance(c, np.array([[1 * PX, 0, 0]]))), rtol=1e-12)


def test_effects_off_by_default_and_as_stated():
    base = CameraConfig(**SMALL)
    a = irradiance(base, np.zeros((1, 3)))
    # illumination: +20 % at the right edge, -20 % at the left, linear in x
    g = irradiance(CameraConfig(illumination_gradient=0.2, **SMALL), np.zeros((1, 3)))
    np.testing.assert_allclose(g[:, -1] / a[:, -1], 1.2, rtol=1e-12)
    np.testing.assert_allclose(g[:, 0] / a[:, 0], 0.8, rtol=1e-12)
    # defocus widens every edge: less contrast in the gradient
    d = irradiance(CameraConfig(defocus_px=2.0, **SMALL), np.zeros((1, 3)))
    assert np.abs(np.diff(d, axis=1)).max() < 0.6 * np.abs(np.diff(a, axis=1)).max()
    # radial distortion: the centre stays, the corners move (barrel for k1 < 0)
    k = irradiance(CameraConfig(distortion_k1=-0.05, **SMALL), np.zeros((1, 3)))
    np.testing.assert_allclose(k[120:136, 120:136], a[120:136, 120:136], rtol=1e-3)
    assert np.abs(k[:20] - a[:20]).max() > 0.3 * a.max()  # the grid lines near the top edge moved


def test_collector_listed_triggers():
    c = CameraConfig(width=32, height=32, trigger_ticks=(3, 40, 41 + 20), exposure_s=0.001, every_ticks=None,
                     **{k: v for k, v in SMALL.items() if k not in ("width", "height")})
    fc = FrameCollector(c, 20000.0, start_tick=10)  # tick 3 has passed before the run starts
    frames = fc.feed(10, np.zeros((60, 3))) + fc.feed(70, np.zeros((20, 3)))
    assert [f.trigger_tick for f in frames] == [40, 61] and [f.frame_id for f in frames] == [0, 1]
    with pytest.raises(ValueError, match="closer than the exposure"):
        FrameCollector(CameraConfig(trigger_ticks=(0, 5), every_ticks=None), 20000.0)


def test_collector_is_chunk_invariant():
    c = CameraConfig(width=64, height=64, every_ticks=50, exposure_s=0.001, **{k: v for k, v in SMALL.items() if k not in ("width", "height")})
    n = 400
    poses = np.column_stack([np.arange(n) * 3e-8, np.arange(n) * -1e-8, np.arange(n) * 2e-6])
    whole = FrameCollector(c, 20000.0).feed(0, poses)
    fc = FrameCollector(c, 20000.0)
    parts, t0 = [], 0
    for size in (7, 1, 50, 13, 129, 200):
        parts += fc.feed(t0, poses[t0:t0 + size])
        t0 += size
    assert [f.trigger_tick for f in whole] == list(range(0, 351, 50)) == [f.trigger_tick for f in parts]
    assert all(np.array_equal(a.image, b.image) for a, b in zip(whole, parts))
    f = whole[2]
    assert f.exposure_ticks == 20 and f.true_pose[0] == pytest.approx(poses[100:120, 0].mean())
    assert f.metadata()["tick"] == 100 and "true_pose" not in f.metadata()
    with pytest.raises(ValueError, match="expected tick"):
        fc.feed(5, poses[:3])
    with pytest.raises(ValueError, match="longer than the frame period"):
        FrameCollector(CameraConfig(every_ticks=10, exposure_s=0.01), 20000.0)


# ---------------------------------------------------------------------------------------- tracker


@pytest.mark.parametrize("target", ["thesis", "speckle"])
def test_known_poses_recovered(target):
    rng = np.random.default_rng(3)
    c = CameraConfig(target=target, **SMALL)
    for pose in [(0.37, -0.21, 0.0), (12.3, 4.55, math.radians(0.7)), (-3.05, 7.8, math.radians(-2.0))]:
        r = _track_pair(c, pose, rng)
        assert r.ok, r.reason
        assert abs(r.x_px - pose[0]) < 0.02 and abs(r.y_px - pose[1]) < 0.02
        assert abs(r.theta_rad - pose[2]) < math.radians(1e-3)  # 256 px frame: short lever arm
        assert 0 < r.x_se_px < 0.02


def test_pixel_locking_is_below_target_at_every_phase():
    c = CameraConfig(**SMALL)
    errors = []
    for phase in (0.1, 0.25, 0.4, 0.5, 0.6, 0.75, 0.9):
        r = _track_pair(c, (phase, -phase, 0.0), noise=False)
        errors.append((r.x_px - phase, r.y_px + phase))
    errors = np.array(errors)
    assert np.abs(errors).max() < 0.005, errors


def _independent_frame(pose_px, size=256, ss=4, pitch=80.0, half_w=3.0, radial_deg=15.0, blur=1.0, centre=None):
    """A second renderer, sharing nothing with idmbench.model.camera: supersampled rasterisation
    (ss x ss samples per pixel, each an exact box coverage for its own width), numerical Gaussian
    blur, box-average to pixels. Returns intensities in [0, 1] (ink dark)."""
    from scipy import ndimage

    cu = cv = (size - 1) / 2.0 if centre is None else centre
    fine = (np.arange(size * ss) + 0.5) / ss - 0.5  # sample centres in pixel coordinates
    u, v = np.meshgrid(fine, fine)
    x, y = u - cu - pose_px[0], (cv - v) - pose_px[1]
    c, s = math.cos(pose_px[2]), math.sin(pose_px[2])
    px, py = c * x + s * y, -s * x + c * y
    ink = np.zeros_like(px)
    h = 1.0 / ss

    def add(d):
        np.maximum(ink, np.clip((half_w - np.abs(d)) / h + 0.5, 0, 1), out=ink)

    add(px - pitch * np.round(px / pitch))
    add(py - pitch * np.round(py / pitch))
    for a in np.radians(np.arange(0, 180, radial_deg)):
        add(-px * math.sin(a) + py * math.cos(a))
    img = 0.9 - 0.8 * ink
    img = ndimage.gaussian_filter(img, blur * ss, mode="nearest", truncate=4.0)
    return img.reshape(size, ss, size, ss).mean(axis=(1, 3))


def test_independent_renderer_poses_recovered():
    rng = np.random.default_rng(11)

    def noisy(img):  # ~ 16000 e- paper, shot noise, 12 bit
        e = rng.poisson(img * 18000.0)
        return np.clip(np.rint(e * 0.2), 0, 4095).astype(np.uint16)

    f0 = noisy(_independent_frame((0, 0, 0)))
    poses = [(0.25, 0.0, 0.0), (0.5, -0.75, 0.0), (3.4, 2.15, math.radians(0.4)), (-6.6, 1.05, math.radians(1.5))]
    results = list(track_frames([f0] + [noisy(_independent_frame(p)) for p in poses]))
    for p, r in zip(poses, results[1:]):
        assert r.ok, r.reason
        assert abs(r.x_px - p[0]) < 0.02 and abs(r.y_px - p[1]) < 0.02, (p, r)
        assert abs(math.degrees(r.theta_rad - p[2])) < 2e-3, (p, r)


def test_phase_correlation_shift_wraps_and_unwraps():
    c = CameraConfig(target="speckle", width=128, height=128)
    a = irradiance(c, np.zeros((1, 3)))
    for d in ((-20.0, 9.0), (31.0, -40.0)):
        b = irradiance(c, np.array([[d[0] * PX, d[1] * PX, 0]]))
        tx, ty, _ = coarse_translation(a, b, 63.5, 63.5)
        assert abs(tx - d[0]) < 0.6 and abs(ty - d[1]) < 0.6
    # a periodic pattern shifted by 100 px reads as -28 modulo 128; the prediction picks the copy
    per = np.tile(a[:64, :64], (2, 2))
    sh = np.roll(per, 36, axis=1)  # content moves right by 36 = 100 - 64: modulo 64 it is also -28
    tx, _, _ = coarse_translation(per, sh, 63.5, 63.5, predicted=(100.0, 0.0))
    assert abs(tx - 100.0) < 0.6


def test_phase_correlation_without_phase_normalisation_on_dim_frames():
    """The trap: skimage's default normalization="phase" whitens the noise with the signal; on a
    dim 8-bit frame it scatters several times more than plain cross-correlation (which we use)."""
    from skimage.registration import phase_cross_correlation

    rng = np.random.default_rng(0)
    c = CameraConfig(full_well_e=300, read_noise_e=30, bit_depth=8, **SMALL)
    e0, e1 = irradiance(c, np.zeros((1, 3))), irradiance(c, np.array([[13.3 * PX, -7.6 * PX, 0]]))
    ours, phase = [], []
    for _ in range(6):
        a, b = expose(c, e0, rng).astype(np.float32), expose(c, e1, rng).astype(np.float32)
        tx, ty, _ = coarse_translation(a, b, 127.5, 127.5)
        ours.append(math.hypot(tx - 13.3, ty + 7.6))
        w = np.hanning(256)[:, None] * np.hanning(256)[None, :]
        sh, _, _ = phase_cross_correlation((a - a.mean()) * w, (b - b.mean()) * w, upsample_factor=10)
        phase.append(math.hypot(-sh[1] - 13.3, -sh[0] - 7.6))
    assert max(ours) < 0.25 and np.median(phase) > 2 * np.median(ours)


def test_blank_and_foreign_frames_are_flagged_not_guessed():
    rng = np.random.default_rng(5)
    c = CameraConfig(**SMALL)
    f0 = render_frame(c, np.zeros((1, 3)), rng)
    blank = expose(c, np.full((256, 256), 15000.0), rng)
    other = render_frame(CameraConfig(target="speckle", width=256, height=256), np.zeros((1, 3)), rng)
    f3 = render_frame(c, np.array([[0.4 * PX, 0.3 * PX, 0.0]]), rng)
    r = list(track_frames([f0, blank, other, f3]))
    assert not r[1].ok and "no target" in r[1].reason and math.isnan(r[1].x_px)
    assert not r[2].ok and math.isnan(r[2].theta_rad) and r[2].reason
    assert r[3].ok and abs(r[3].x_px - 0.4) < 0.02
    from idmbench.errors import TrackingError

    with pytest.raises(TrackingError, match="no target"):
        Tracker(blank)


def test_motion_out_of_the_first_frame_reanchors_without_drift():
    rng = np.random.default_rng(8)
    c = CameraConfig(target="speckle", width=192, height=192)
    steps = np.arange(0, 13) * 11.3  # 136 px in all: most of the first frame leaves the view
    frames = [render_frame(c, np.array([[s * PX, -0.5 * s * PX, math.radians(0.02 * s)]]), rng) for s in steps]
    r = list(track_frames(frames))
    assert all(p.ok for p in r), [p.reason for p in r]
    assert r[-1].anchor > 0
    assert abs(r[-1].x_px - steps[-1]) < 0.05 and abs(r[-1].y_px + 0.5 * steps[-1]) < 0.05
    assert r[-1].x_se_px > r[1].x_se_px  # the re-anchoring is in the stated uncertainty


# ---------------------------------------------------------------------------------------- TIFF, CLI


def _stack(tmp_path, n=3, size=128, shift_px=0.3, name="run.tif", **cfg):
    c = CameraConfig(width=size, height=size, every_ticks=100, exposure_s=0.001,
                     **{"grid_pitch_m": 0.5e-3, "line_width_m": 50e-6, "radial_step_deg": 15.0, **cfg})
    fc = FrameCollector(c, 20000.0)
    poses = np.zeros((100 * n, 3))
    poses[:, 0] = np.arange(100 * n) * shift_px / 100 * PX
    frames = fc.feed(0, poses)
    path = tmp_path / name
    with FrameStackWriter(path, pixel_size_m=c.pixel_size_m, gain_dn_per_e=c.gain_dn_per_e, bit_depth=c.bit_depth,
                          fs_hz=20000.0, cycles=7) as w:
        for f in frames:
            w.write(f.image, **f.metadata())
    return path, frames


def test_tiff_round_trip_is_an_imagej_stack(tmp_path):
    import tifffile

    path, frames = _stack(tmp_path)
    assert not (tmp_path / "run.tif.partial").exists()
    with tifffile.TiffFile(path) as tif:
        assert tif.is_imagej and tif.series[0].axes == "TYX" and tif.series[0].shape == (3, 128, 128)
        assert tif.imagej_metadata["unit"] == "um"
        num, den = tif.pages[0].tags["XResolution"].value
        assert num / den == pytest.approx(0.1)  # pixels per um
    st = read_frames(path)
    assert st.pixel_size_m == pytest.approx(10e-6) and st.run_meta["cycles"] == 7
    for f, img, meta in zip(frames, st.images, st.frame_meta):
        assert np.array_equal(img, f.image)
        assert meta["frame_id"] == f.frame_id and meta["tick"] == f.trigger_tick
        assert meta["exposure_s"] == pytest.approx(0.001) and meta["bit_depth"] == 12
        assert meta["gain_dn_per_e"] == pytest.approx(f.gain_dn_per_e)


def test_tiff_writer_keeps_a_partial_file_on_failure(tmp_path):
    path = tmp_path / "x.tif"
    with pytest.raises(RuntimeError):
        with FrameStackWriter(path, pixel_size_m=5e-6) as w:
            w.write(np.zeros((32, 32), np.uint16), tick=0)
            raise RuntimeError("run died")
    st = read_frames(tmp_path / "x.tif.partial")
    assert len(st) == 1 and st.frame_meta[0]["tick"] == 0 and st.pixel_size_m == 5e-6


def _cli(capsys, *args):
    from idmbench.cli.main import main

    with pytest.raises(SystemExit) as exc:
        main([str(a) for a in args])
    cap = capsys.readouterr()
    return exc.value.code, cap.out, cap.err


def test_cli_tracks_a_stack(tmp_path, capsys):
    path, frames = _stack(tmp_path, n=4, shift_px=0.5)
    code, out, err = _cli(capsys, "track", path, "--json", "--out", tmp_path / "p.csv", "--plot", tmp_path / "p.png")
    assert code == 0, err
    assert (tmp_path / "p.png").stat().st_size > 1000
    s = json.loads(out)
    assert s["frames"] == 4 and s["failed"] == []
    true_dx = frames[-1].true_pose[0] - frames[0].true_pose[0]
    assert s["total"]["dx_m"] == pytest.approx(true_dx, abs=0.02 * PX)
    assert s["per_step"]["dx_m"] == pytest.approx(s["total"]["dx_m"] / 7)
    lines = (tmp_path / "p.csv").read_text().splitlines()
    assert lines[0].startswith("# ") and "frame,t_s,x_m,y_m,theta_deg,x_se_m,y_se_m,theta_se_deg,ok" in lines


def test_cli_bad_input_one_line_nonzero(tmp_path, capsys):
    import imageio.v3 as iio

    empty = tmp_path / "empty"
    empty.mkdir()
    code, _, err = _cli(capsys, "track", empty)
    assert code == 1 and "no .tif/.tiff/.png frames" in err and len(err.strip().splitlines()) == 1

    pngs = tmp_path / "pngs"
    pngs.mkdir()
    c = CameraConfig(width=96, height=96, grid_pitch_m=0.4e-3, line_width_m=40e-6)
    img = (render_frame(c, np.zeros((1, 3)), np.random.default_rng(0)) >> 4).astype(np.uint8)
    iio.imwrite(pngs / "a.png", img)
    iio.imwrite(pngs / "b.png", img)
    code, _, err = _cli(capsys, "track", pngs)
    assert code == 1 and "pixel size unknown" in err and len(err.strip().splitlines()) == 1
    code, out, err = _cli(capsys, "track", pngs, "--pixel-size-um", "10", "--json")
    assert code == 0, err

    iio.imwrite(pngs / "c.png", img[:80])
    code, _, err = _cli(capsys, "track", pngs, "--pixel-size-um", "10")
    assert code == 1 and "mixed sizes" in err and len(err.strip().splitlines()) == 1

    blank = tmp_path / "blank"
    blank.mkdir()
    iio.imwrite(blank / "0.png", np.full((96, 96), 128, np.uint8))
    iio.imwrite(blank / "1.png", img)
    code, _, err = _cli(capsys, "track", blank, "--pixel-size-um", "10")
    assert code == 1 and "no target" in err and len(err.strip().splitlines()) == 1

    bad = tmp_path / "bad.tif"
    bad.write_bytes(b"not a tiff at all")
    code, _, err = _cli(capsys, "track", bad)
    assert code == 1 and "not a readable TIFF" in err and len(err.strip().splitlines()) == 1

    # a frame without a target in the middle: tracked around it, flagged, non-zero exit
    iio.imwrite(pngs / "c.png", np.full((96, 96), 128, np.uint8))
    code, out, err = _cli(capsys, "track", pngs, "--pixel-size-um", "10", "--out", tmp_path / "p.csv")
    assert code == 1 and "1 of 3 frames could not be tracked" in err
    assert (tmp_path / "p.csv").read_text().strip().splitlines()[-1].endswith(",0")
