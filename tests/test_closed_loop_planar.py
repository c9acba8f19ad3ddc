"""The planar goto's step choice (pure): NNLS against scipy, and the pairs it picks."""

import numpy as np
import pytest
from scipy.optimize import nnls as scipy_nnls

from idmbench.control.planar import STEP_KINDS, PlanarStepTable, choose_planar_step, nnls

# one cycle of each kind on the nominal planar model at 500 Hz, 100 V (dx um, dy um, dtheta urad)
MEASURED = np.array([[1.709, 0.924, 0.012], [-0.055, 1.941, 0.012], [-1.656, 1.018, 0.012], [-1.655, -1.018, 0.0],
                     [-0.055, -1.942, 0.012], [1.709, -0.925, 0.0], [-0.0007, -0.0002, -65.7], [-0.0005, -0.0005, 56.9]])
TABLE = PlanarStepTable(STEP_KINDS, MEASURED * np.array([1e-6, 1e-6, 1e-6]))


def test_nnls_matches_scipy_on_random_problems():
    rng = np.random.default_rng(3)
    for _ in range(200):
        m, n = rng.integers(2, 6), rng.integers(1, 9)
        a, b = rng.normal(size=(m, n)), rng.normal(size=m)
        x = nnls(a, b)
        ref, _ = scipy_nnls(a, b)
        assert np.all(x >= 0)
        assert np.linalg.norm(a @ x - b) == pytest.approx(np.linalg.norm(a @ ref - b), abs=1e-9)


@pytest.mark.parametrize("error, kind", [
    ((0, 10e-6, 0), "pair90"), ((0, -10e-6, 0), "pair270"), ((10e-6, 5.4e-6, 0), "pair30"),
    ((-10e-6, -6e-6, 0), "pair210"), ((0, 0, -300e-6), "rot_cw"), ((0, 0, 200e-6), "rot_ccw"),
])
def test_the_step_toward_an_error_is_the_pair_or_rotation_that_points_there(error, kind):
    got, cycles, plan = choose_planar_step(TABLE, np.array(error))
    assert got == kind and cycles > 1 and np.all(plan >= 0)


def test_pure_x_is_made_of_pairs_that_reach_it():
    _, _, plan = choose_planar_step(TABLE, np.array([10e-6, 0.0, 0.0]))
    used = {STEP_KINDS[i] for i in np.flatnonzero(plan > 0.01)}
    assert "pair30" in used and len(used) >= 2 and not used & {"pair150", "pair210"}  # no pair pointing back
    moved = TABLE.matrix().dot(plan)
    assert np.allclose(moved, [10e-6, 0, 0], atol=1e-9)
