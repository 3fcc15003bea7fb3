"""The lift check: a grasp run by the pipeline's executor on the twin, table and gravity included."""

from __future__ import annotations

import numpy as np
import pytest

from planner.nodes import _hand_status, _pose
from planner.objects import named_object
from planner.robots.description import load_assembly
from planner.robots.hand_model import HandModel
from sim_twin.lift_check import LiftCheck


@pytest.fixture(scope="module")
def check():
    return LiftCheck(load_assembly("leap", "xarm7"))


def bringup(offset=(0.0, 0.0, 0.0)):
    """The LEAP config's side grasp of the cylinder (palm in the object frame), as a wrist pose and joints."""
    hand = HandModel(load_assembly("leap"))
    grasp = hand.kinematics.assembly.hand.config.bringup_grasp
    palm = _pose(np.add(grasp.palm_xyz, offset), grasp.palm_rpy)
    q, wrist, _ = _hand_status(hand, palm, grasp.joints)
    return wrist, dict(zip(hand.joint_names, map(float, q)))  # every joint, as grasp files give them


def test_the_bringup_grasp_lifts_the_cylinder(check):
    wrist, joints = bringup()
    result = check(named_object("cylinder"), wrist, joints)
    assert result.success and result.outcome == "lifted" and result.rise > 0.08, result
    assert result.phases[-3:] == ("lift", "hold", "done") and "thumb_tip_head" in result.reason


def test_a_grasp_beside_the_object_finds_no_contact_and_one_under_the_table_is_unplannable(check):
    wrist, joints = bringup((0.0, -0.20, 0.0))  # the same hand 20 cm to the side: it closes on air
    beside = check(named_object("cylinder"), wrist, joints)
    assert not beside.success and beside.outcome == "no_contact" and "lift" not in beside.phases, beside
    wrist, joints = bringup((0.0, 0.0, -0.12))  # the palm 7 cm below the table top
    under = check(named_object("cylinder"), wrist, joints)
    assert not under.success and under.outcome == "unplannable" and under.phases == (), under
