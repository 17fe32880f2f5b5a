"""The swing foot's target read from the torso as it is (gss.control.targets.anchored_swing)."""

from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest

from gss.control.targets import MotionTargets, anchored_swing
from gss.motions import make_motion


@pytest.fixture(scope="module")
def stepping():
    return MotionTargets(make_motion("stepping", np.random.default_rng(3), 8.0))


def _single_ticks(targets: MotionTargets) -> np.ndarray:
    fs = targets.motion.footsteps[0]
    return np.arange(fs.tick_lift + 5, fs.tick_land - 5, 17)


def _torso(pos, rot, twist):
    return SimpleNamespace(torso_pos=pos, torso_rot=rot, torso_vel=twist)


def test_on_the_planned_torso_the_anchored_target_is_the_plans(stepping):
    for k in _single_ticks(stepping):
        t = stepping.target(int(k))
        state = _torso(stepping.torso_pos[k], stepping.torso_rot[k], stepping.torso_vel[k])
        a = anchored_swing(t, state, stepping.torso_acc[k])
        assert a.swing_pos == pytest.approx(t.swing_pos, abs=1e-9)
        assert a.swing_rot == pytest.approx(t.swing_rot, abs=1e-9)
        assert a.swing_vel == pytest.approx(t.swing_vel, abs=1e-6)
        assert a.swing_acc == pytest.approx(t.swing_acc, abs=1e-4)


def _leaning(stepping):
    """A mid-swing target and a torso leaning 8° and 5° off its plan, shifted by a few cm."""
    k = int(_single_ticks(stepping)[2])
    lean = pin.exp3(np.array([np.radians(8.0), np.radians(-5.0), 0.0]))
    rot = lean @ stepping.torso_rot[k]
    pos = stepping.torso_pos[k] + np.array([0.03, -0.05, -0.01])
    return stepping.target(k), pos, rot


def test_a_leaning_torso_keeps_the_foot_on_its_planned_pose_on_the_platform(stepping):
    t, pos, rot = _leaning(stepping)
    a = anchored_swing(t, _torso(pos, rot, np.zeros(6)), np.zeros(6))
    sole_pos, sole_rot, _, _ = t.swing_sole
    # Back in the platform frame the anchored target is the planned sole, flat as planned ...
    assert pos + rot @ a.swing_pos == pytest.approx(sole_pos, abs=1e-12)
    assert rot @ a.swing_rot == pytest.approx(sole_rot, abs=1e-12)
    # ... where the plan's own torso-relative target would tilt the sole by the lean.
    tilted = rot @ t.swing_rot
    assert np.degrees(np.linalg.norm(pin.log3(tilted.T @ sole_rot))) > 9.0


def test_the_anchored_rates_are_the_derivatives_of_the_relative_pose(stepping):
    k = int(_single_ticks(stepping)[1])
    t = stepping.target(k)
    sole_pos, sole_rot, twist, acc = t.swing_sole
    p0, r0 = np.array([0.01, 0.02, 0.55]), pin.exp3(np.array([0.1, -0.05, 0.02]))
    v_t, a_t = np.array([0.1, -0.2, 0.05, 0.3, -0.1, 0.2]), np.array([0.5, 0.2, -0.3, 1, 2, -1])
    h = 1e-5

    def at(s: float):
        """Torso and sole moved along their twists for s seconds (second order)."""
        torso = _torso(
            p0 + v_t[:3] * s + 0.5 * a_t[:3] * s * s,
            pin.exp3(v_t[3:] * s + 0.5 * a_t[3:] * s * s) @ r0,
            np.concatenate([v_t[:3] + a_t[:3] * s, v_t[3:] + a_t[3:] * s]),
        )
        moved = (
            sole_pos + twist[:3] * s + 0.5 * acc[:3] * s * s,
            pin.exp3(twist[3:] * s + 0.5 * acc[3:] * s * s) @ sole_rot,
            np.concatenate([twist[:3] + acc[:3] * s, twist[3:] + acc[3:] * s]),
            acc,
        )
        target = t.__class__(**{**t.__dict__, "swing_sole": moved})
        return anchored_swing(target, torso, a_t)

    mid, ahead, behind = at(0.0), at(h), at(-h)
    assert (ahead.swing_pos - behind.swing_pos) / (2 * h) == pytest.approx(
        mid.swing_vel[:3], abs=1e-6
    )
    assert (ahead.swing_vel - behind.swing_vel) / (2 * h) == pytest.approx(mid.swing_acc, abs=1e-4)
    w_rel = pin.log3(behind.swing_rot.T @ ahead.swing_rot) / (2 * h)  # in the relative frame
    assert mid.swing_rot @ w_rel == pytest.approx(mid.swing_vel[3:], abs=1e-6)


def test_double_support_is_left_alone(stepping):
    t = stepping.target(0)
    assert t.swing_sole is None
    assert anchored_swing(t, _torso(np.zeros(3), np.eye(3), np.zeros(6)), np.zeros(6)) is t


def test_footprint_centre_is_the_feet_where_they_stand_or_will_land(stepping):
    fs = stepping.motion.footsteps[0]
    stance = "R" if fs.side == "L" else "L"
    mid_swing = (fs.tick_lift + fs.tick_land) // 2
    c = stepping.target(mid_swing).footprint_centre
    landing = fs.landing[:3]
    assert c[:2] == pytest.approx(0.5 * (stepping.sole_pos[stance][mid_swing] + landing)[:2])
    assert c[2] == 0.0
    c0 = stepping.target(0).footprint_centre
    assert c0 == pytest.approx(0.5 * (stepping.sole_pos["L"][0] + stepping.sole_pos["R"][0]))
    single = MotionTargets(make_motion("single", np.random.default_rng(0), 4.0))
    k_lifted = single.n - 1
    assert single.target(k_lifted).footprint_centre is None  # that foot is not put down again
    assert single.target(0).footprint_centre is not None


def test_com_height_counts_from_the_footprint_centre_on_a_tilt():
    from gss.control.adjustments import com_support_target
    from gss.control.task_model import PlatformKinematics

    tilt = np.radians([20.0, -10.0, 0.0])
    platform = PlatformKinematics.from_state(np.r_[0, 0, 0, tilt], np.zeros(6), np.zeros(6), 9.81)
    up = -platform.gravity / np.linalg.norm(platform.gravity)
    centre, sole = np.zeros(3), np.array([0.0, 0.07, 0.0])  # over the uphill (left) sole
    target, _ = com_support_target(sole, np.zeros(3), up, 0.5, platform, centre)
    assert float(up @ (target - centre)) == pytest.approx(0.5)  # no higher than over the centre
    assert float(up @ (target - sole)) < 0.5 - 0.07 * np.sin(np.radians(19.0))
    # horizontally (across gravity) still above the sole
    off = target - sole
    assert np.linalg.norm(off - (up @ off) * up) == pytest.approx(0.0, abs=1e-12)
    level = PlatformKinematics.from_state(np.zeros(6), np.zeros(6), np.zeros(6), 9.81)
    up0 = -level.gravity / np.linalg.norm(level.gravity)
    a, va = com_support_target(sole, np.ones(3), up0, 0.5, level, centre)
    b, vb = com_support_target(sole, np.ones(3), up0, 0.5, level, None)
    assert a == pytest.approx(b) and va[:2] == pytest.approx(vb[:2])


def test_a_selection_that_holds_no_position_carries_the_foot_along_the_platform(stepping):
    t, pos, rot = _leaning(stepping)
    k = int(_single_ticks(stepping)[2])
    a = anchored_swing(t, _torso(pos, rot, np.zeros(6)), np.zeros(6), along="torso")
    sole_pos, sole_rot, _, _ = t.swing_sole
    carried = pos + rot @ t.swing_pos  # where the plan's torso-relative foot is now
    on_platform = pos + rot @ a.swing_pos
    assert on_platform[:2] == pytest.approx(carried[:2], abs=1e-12)
    assert on_platform[2] == pytest.approx(sole_pos[2], abs=1e-12)  # height above the platform
    assert rot @ a.swing_rot == pytest.approx(sole_rot, abs=1e-12)  # flat as planned
    # On the planned torso both forms are the plan.
    state = _torso(stepping.torso_pos[k], stepping.torso_rot[k], stepping.torso_vel[k])
    b = anchored_swing(t, state, stepping.torso_acc[k], along="torso")
    assert b.swing_pos == pytest.approx(t.swing_pos, abs=1e-9)
    assert b.swing_vel == pytest.approx(t.swing_vel, abs=1e-6)
    assert b.swing_acc == pytest.approx(t.swing_acc, abs=1e-4)


def test_only_te_holds_no_position():
    from gss.catalog import FAMILIES
    from gss.control.controllers import holds_position, selection

    assert [f for f in FAMILIES if not holds_position(selection(f))] == ["TE"]


def _with_foot(torso, swing_pos, swing_vel):
    return SimpleNamespace(**torso.__dict__, swing_pos=swing_pos, swing_vel=swing_vel)


def test_a_foot_left_to_balance_rows_keeps_the_planned_height_where_it_is(stepping):
    t, pos, rot = _leaning(stepping)
    sole_pos, sole_rot, twist, _ = t.swing_sole
    # the foot kicked 12 cm out and 6 cm forward of its plan (FC, FB move it for balance)
    foot = sole_pos + np.array([0.06, -0.12, 0.04])
    torso = _torso(pos, rot, np.array([0.1, 0.0, 0.0, 0.0, 0.2, 0.0]))
    rel_vel = np.array([0.3, -0.2, 0.1, 0.0, 0.0, 0.0])
    state = _with_foot(torso, rot.T @ (foot - pos), rel_vel)
    a = anchored_swing(t, state, np.zeros(6), along="foot")
    on_platform = pos + rot @ a.swing_pos
    assert on_platform[:2] == pytest.approx(foot[:2], abs=1e-12)  # where the foot is ...
    assert on_platform[2] == pytest.approx(sole_pos[2], abs=1e-12)  # ... at the planned height
    assert rot @ a.swing_rot == pytest.approx(sole_rot, abs=1e-12)
    # its x, y rate is the foot's own (torso twist plus the leg's), z the plan's
    arm = rot @ state.swing_pos
    foot_vel = torso.torso_vel[:3] + np.cross(torso.torso_vel[3:], arm) + rot @ rel_vel[:3]
    w_b = rot.T @ torso.torso_vel[3:]
    platform_rate = rot @ (a.swing_vel[:3] + np.cross(w_b, a.swing_pos)) + torso.torso_vel[:3]
    assert platform_rate[:2] == pytest.approx(foot_vel[:2], abs=1e-12)
    assert platform_rate[2] == pytest.approx(twist[2], abs=1e-12)
    with pytest.raises(ValueError, match="along"):
        anchored_swing(t, state, np.zeros(6), along="nowhere")


def test_the_swing_placement_of_each_family():
    from gss.catalog import FAMILIES
    from gss.control.controllers import selection, swing_placement, swing_rows_tracked

    def placement(family: str) -> str:
        sel = selection(family)
        return swing_placement(sel, swing_rows_tracked(sel))

    assert {f: placement(f) for f in (*FAMILIES, "track")} == {
        "TC": "plan",
        "TB": "plan",
        "track": "plan",
        "TE": "torso",
        "FC": "foot",
        "FE": "foot",
        "FB": "foot",
    }


def test_fc_moves_the_com_along_the_platform_and_keeps_the_swing_foot_height():
    from gss.control.actions import COM, SWING, SWING_ROT, TORSO
    from gss.control.controllers import selection

    fc = set(selection("FC").tolist())
    assert len(fc) == 12
    assert fc == set(TORSO) | set(COM[:2]) | {SWING[2]} | set(SWING_ROT)
