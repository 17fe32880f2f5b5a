"""The one list of the 113 system variables (Table 2, docs/design.md#system-variables)."""

from __future__ import annotations

import pytest

from gss.estimation import system_variables as sv
from robot_io.robot_model import JOINT_NAMES


def test_there_are_113_unique_names_in_table_2_order():
    assert sv.N_VARIABLES == 113 == len(sv.VARIABLE_NAMES) == len(set(sv.VARIABLE_NAMES))
    assert sv.VARIABLE_NAMES[0] == "theta.L_hip_yaw"
    assert sv.VARIABLE_NAMES[-1] == "ddplatform.th3"
    order = list(sv.CATEGORIES)
    assert order == ["joint", "torso", "swing_foot", "com", "zmp", "inertial", "flip", "platform"]


def test_category_sizes_match_table_2():
    sizes = {k: s.stop - s.start for k, s in sv.CATEGORIES.items()}
    assert sizes == {
        "joint": 36,
        "torso": 18,
        "swing_foot": 18,
        "com": 9,
        "zmp": 2,
        "inertial": 6,
        "flip": 6,
        "platform": 18,
    }
    assert sum(sizes.values()) == 113


def test_groups_tile_the_vector_without_gaps():
    stops = 0
    for name, s in sv.GROUPS.items():
        assert s.start == stops, name
        stops = s.stop
        for i in range(s.start, s.stop):
            assert sv.VARIABLE_NAMES[i].split(".")[0] == name
    assert stops == 113
    assert [sv.GROUPS[g].stop - sv.GROUPS[g].start for g in ("theta", "torso", "com", "flip")] == [
        12,
        6,
        3,
        2,
    ]


def test_names_index_and_units():
    assert [sv.VARIABLE_NAMES[sv.index(f"theta.{j}")] for j in JOINT_NAMES] == [
        f"theta.{j}" for j in JOINT_NAMES
    ]
    assert sv.index("dtheta.L_hip_yaw") == 12
    assert sv.index("torso.x") == 36 and sv.index("torso.th3") == 41
    assert sv.indices(["zmp.x", "zmp.y"]) == [81, 82]
    assert sv.UNITS["ddcom.z"] == "m/s^2"
    assert sv.UNITS["dtorso.th2"] == "rad/s"
    assert sv.UNITS["force.y"] == "N" and sv.UNITS["moment.z"] == "N m"
    assert sv.UNITS["flip.th1"] == "rad" and sv.UNITS["ddflip.th2"] == "rad/s^2"
    assert all(v.unit and v.frame and v.description for v in sv.VARIABLES)
    with pytest.raises(KeyError, match="unknown system variable"):
        sv.index("com.w")
    assert len(sv.describe().splitlines()) == 113
