"""Contact geometry formulas against hand-computed cases and scipy."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from robot_io.contact import (
    SupportZone,
    flip_angles,
    kabsch_rotation,
    zmp_from_points,
    zmp_from_wrenches,
)
from robot_io.frames import euler321_matrix


def test_zmp_of_a_pure_vertical_force_is_its_point():
    # 100 N up at (0.1, 0.02, 0) expressed at a sensor at the origin: τ = r × f.
    f = np.array([0, 0, 100.0])
    r = np.array([0.1, 0.02, 0])
    wrench = np.concatenate([f, np.cross(r, f)])[None]
    zmp, fn = zmp_from_wrenches(
        np.zeros((1, 3)), np.eye(3)[None], wrench, np.zeros(3), np.array([0, 0, 1.0])
    )
    np.testing.assert_allclose(zmp, [0.1, 0.02, 0], atol=1e-15)
    assert fn == 100.0


def test_zmp_two_feet_hand_computed():
    # Left foot 200 N at y=+0.1, right 100 N at y=-0.1 (both at their sensor origins):
    # ZMP y = (200·0.1 − 100·0.1)/300 = 0.0333…
    origins = np.array([[0, 0.1, 0], [0, -0.1, 0]])
    wrenches = np.array([[0, 0, 200.0, 0, 0, 0], [0, 0, 100.0, 0, 0, 0]])
    zmp, fn = zmp_from_wrenches(
        origins, np.tile(np.eye(3), (2, 1, 1)), wrenches, np.zeros(3), np.array([0, 0, 1.0])
    )
    np.testing.assert_allclose(zmp, [0, 1 / 30, 0], atol=1e-15)
    np.testing.assert_allclose(zmp_from_points(origins, np.array([200.0, 100.0])), zmp)
    assert fn == 300.0


def test_zmp_without_contact_is_nan():
    zmp, fn = zmp_from_wrenches(
        np.zeros((1, 3)), np.eye(3)[None], np.zeros((1, 6)), np.zeros(3), np.array([0, 0, 1.0])
    )
    assert np.all(np.isnan(zmp)) and fn == 0


def test_support_zone_margin_hand_computed():
    corners = np.array([[0.09, 0.1], [0.09, -0.1], [-0.09, -0.1], [-0.09, 0.1], [0.0, 0.0]])
    zone = SupportZone(corners)
    assert len(zone.vertices) == 4  # the interior point is not a vertex
    assert zone.margin(np.zeros(2)) == pytest.approx(0.09)
    assert zone.margin(np.array([0.05, 0.0])) == pytest.approx(0.04)
    assert zone.margin(np.array([0.12, 0.0])) == pytest.approx(-0.03)


def test_kabsch_matches_scipy_align_vectors():
    rng = np.random.default_rng(0)
    for _ in range(20):
        nominal = rng.normal(size=(8, 3))
        rot = Rotation.random(random_state=rng)
        current = rot.apply(nominal) + rng.normal(size=3)
        a = current - current.mean(axis=0)
        b = nominal - nominal.mean(axis=0)
        ref, _ = Rotation.align_vectors(a, b)
        np.testing.assert_allclose(kabsch_rotation(current, nominal), ref.as_matrix(), atol=1e-9)


def test_flip_angles_are_321_roll_and_pitch():
    nominal = np.array([[0.09, 0.045, 0], [0.09, -0.045, 0], [-0.09, -0.045, 0], [-0.09, 0.045, 0]])
    r = euler321_matrix(np.array([0.2, -0.1, 0.3]))
    np.testing.assert_allclose(flip_angles(nominal @ r.T, nominal), [0.2, -0.1], atol=1e-12)
