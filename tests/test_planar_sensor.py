"""The planar stage's three-axis laser: geometry round trip, word format, noise stream."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from idmbench.model.constants import count_m
from idmbench.model.planar_sensor import LaserGeometry, PlanarLaser, axes_to_pose, counts_to_pose, pose_to_axes
from idmbench.model.sensor import decode_words, encode_words

GEOM = LaserGeometry(baseline_m=0.08, mirror_offset_m=0.062)


@settings(max_examples=200, deadline=None)
@given(x=st.floats(-5e-3, 5e-3), y=st.floats(-5e-3, 5e-3), th=st.floats(-0.35, 0.35),
       b=st.floats(0.01, 0.2), a=st.floats(0.0, 0.1))
def test_pose_axes_round_trip_is_exact(x, y, th, b, a):
    g = LaserGeometry(baseline_m=b, mirror_offset_m=a)
    pose = np.array([[x, y, th]])
    back = axes_to_pose(pose_to_axes(pose, g), g)
    assert np.allclose(back, pose, rtol=0, atol=1e-15)


def test_axes_follow_the_mirror_geometry():
    # a pure rotation about the centre moves the two y beams by +-b/2 tan(theta) and the x beam by a (sec - 1)
    th = np.deg2rad(2.0)
    ax = pose_to_axes(np.array([[0.0, 0.0, th]]), GEOM)[0]
    assert ax[1] == pytest.approx(0.04 * np.tan(th) + 0.062 * (1 / np.cos(th) - 1), rel=1e-12)
    assert ax[2] == pytest.approx(-0.04 * np.tan(th) + 0.062 * (1 / np.cos(th) - 1), rel=1e-12)
    assert ax[0] == pytest.approx(0.062 * (1 / np.cos(th) - 1), rel=1e-12)
    # a translation moves each axis by its own component only
    assert np.allclose(pose_to_axes(np.array([[1e-6, -2e-6, 0.0]]), GEOM), [[1e-6, -2e-6, -2e-6]])


def test_counts_through_words_give_the_pose_to_a_count():
    rng = np.random.default_rng(3)
    pose = np.column_stack([rng.uniform(-1e-4, 1e-4, 50), rng.uniform(-1e-4, 1e-4, 50), rng.uniform(-0.2, 0.2, 50)])
    laser = PlanarLaser(GEOM, optics_n=128, noise_m=0.0)
    words = encode_words(laser.counts(pose))
    assert words.shape == (50, 3) and np.all(words >> np.uint32(31) == 1)
    counts, valid = decode_words(words)
    back = counts_to_pose(counts, GEOM, 128)
    c = count_m(128)
    assert np.all(np.abs(back[:, :2] - pose[:, :2]) < 2 * c)
    assert np.all(np.abs(back[:, 2] - pose[:, 2]) < 2 * c / GEOM.baseline_m)


def test_noise_is_seeded_and_chunk_invariant():
    pose = np.zeros((1000, 3))
    a = PlanarLaser(GEOM, 128, 2e-9, seed=5)
    b = PlanarLaser(GEOM, 128, 2e-9, seed=5)
    whole = a.counts(pose)
    parts = np.concatenate([b.counts(pose[:333]), b.counts(pose[333:])])
    assert np.array_equal(whole, parts) and whole.std() > 0
    a.reset()
    assert np.array_equal(a.counts(pose), whole)


@pytest.mark.parametrize("kw,msg", [({"baseline_m": 0.0}, "baseline_m must be > 0"),
                                    ({"mirror_offset_m": -1.0}, "mirror_offset_m must be >= 0"),
                                    ({"baseline_m": float("nan")}, "finite")])
def test_bad_geometry_is_refused(kw, msg):
    with pytest.raises(ValueError, match=msg):
        LaserGeometry(**kw)
