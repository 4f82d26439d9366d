"""SPEC §2 push table and kinematics, checked by hand."""

import dataclasses
import math

import pytest
import torch
from helpers import params64, pose

from sosrl.envs.box_pushing import BoxPushingConfig
from sosrl.envs.box_pushing.contact import contact_along
from sosrl.envs.box_pushing.dynamics import step_motion

# Per action: expected (dx, dy) in the box frame for one push, and the turn in degrees.
SINGLE = {
    0: ((0.0, -5.0), 5.0),
    1: ((0.0, -5.0), -5.0),
    2: ((-5.0, 0.0), 0.0),
    3: ((0.0, 5.0), 5.0),
    4: ((0.0, 5.0), -5.0),
    5: ((5.0, 0.0), 0.0),
}


def end_pose(p, actions, cfg=None):
    path = step_motion(params64(cfg), p, torch.tensor([actions]))
    return path.end()[0]


@pytest.mark.parametrize("action", range(6))
@pytest.mark.parametrize("heading", [0.0, 90.0, -30.0])
def test_single_push(action, heading):
    (lx, ly), turn = SINGLE[action]
    c, s = math.cos(math.radians(heading)), math.sin(math.radians(heading))
    out = end_pose(pose(300, 240, heading), [action])
    assert out[0].item() == pytest.approx(300 + c * lx - s * ly, abs=1e-9)
    assert out[1].item() == pytest.approx(240 + s * lx + c * ly, abs=1e-9)
    assert math.degrees(out[2].item()) == pytest.approx(heading + turn, abs=1e-9)


def test_regions_2_and_5_turn_minus_10_degrees_in_place():
    out = end_pose(pose(300, 240, 90), [1, 4])
    assert out[:2].tolist() == pytest.approx([300, 240], abs=1e-9)
    assert math.degrees(out[2].item()) == pytest.approx(80.0, abs=1e-9)


def test_regions_1_and_2_move_10_px_without_turning():
    out = end_pose(pose(300, 240, 0), [0, 1])
    assert out.tolist() == pytest.approx([300, 230, 0.0], abs=1e-9)
    # At 90 degrees the box's -y axis is world +x.
    out = end_pose(pose(300, 240, 90), [0, 1])
    assert out[:2].tolist() == pytest.approx([310, 240], abs=1e-9)


def test_pushes_add_up_and_rotation_uses_the_start_heading():
    out = end_pose(pose(300, 240, 0), [5, 5, 5, 0])
    # 15 px along +x, 5 px along -y, measured in the frame at the step's start; +5 degrees.
    assert out.tolist() == pytest.approx([315, 235, math.radians(5)], abs=1e-9)


def test_opposite_pushes_cancel():
    out = end_pose(pose(300, 240, 37), [2, 5, 2, 5])
    assert out.tolist() == pytest.approx([300, 240, math.radians(37)], abs=1e-9)


def test_push_sizes_come_from_the_config():
    cfg = BoxPushingConfig(push_distance=2.0, push_rotation=3.0)
    out = end_pose(pose(300, 240, 0), [1], cfg)
    assert out.tolist() == pytest.approx([300, 238, math.radians(-3)], abs=1e-9)


def test_substeps_interpolate_linearly_and_end_at_the_end_pose():
    cfg = BoxPushingConfig(substeps=4)
    path = step_motion(params64(cfg), pose(300, 240, 0), torch.tensor([[5, 5]]))
    assert path.x[:, 0].tolist() == pytest.approx([302.5, 305, 307.5, 310])
    assert path.y[:, 0].tolist() == pytest.approx([240] * 4)


def test_collision_is_detected_between_poses_of_a_step():
    # A 180 px step upwards passes an obstacle that neither the start nor the end pose touches.
    cfg = BoxPushingConfig(
        push_distance=30.0, obstacles=((200.0, 210.0, 5.0),), box_start=(200.0, 120.0, 0.0)
    )
    start, up = pose(200, 120, 0), torch.tensor([[3, 4, 3, 4, 3, 4]])
    for substeps, expected in ((1, False), (5, True)):
        p = params64(dataclasses.replace(cfg, substeps=substeps))
        path = step_motion(p, start, up)
        assert path.end()[0, 1].item() == pytest.approx(300)
        collided, reached = contact_along(p, path)
        assert bool(collided) is expected and not bool(reached)


def test_wall_contact_and_goal_line_use_the_outline():
    p = params64(BoxPushingConfig(obstacles=()))
    # Long axis along x: corners reach x = cx + 112.5.
    cases = [
        (pose(407.5, 240, 0), False, True),  # max x exactly on the goal line
        (pose(407.4, 240, 0), False, False),
        (pose(112.5, 240, 0), True, False),  # left corners touch x = 0
        (pose(112.6, 240, 0), False, False),
        (pose(300, 480 - 112.5, 90), True, False),  # upright box touches the top wall
    ]
    for q, wall, goal in cases:
        path = step_motion(p, q, torch.tensor([[2, 5]]))  # no net motion
        collided, reached = contact_along(p, path)
        assert (bool(collided), bool(reached)) == (wall, goal), q


def test_obstacle_contact_is_distance_to_the_outline():
    p = params64(BoxPushingConfig(obstacles=((330.0, 240.0, 10.0),)))
    # Box edge at x = cx + 112.5; the disc's left point is at x = 320.
    for cx, hit in ((207.5, True), (207.4, False)):
        path = step_motion(p, pose(cx, 240, 0), torch.tensor([[2, 5]]))
        assert bool(contact_along(p, path)[0]) is hit
    # Near a corner the distance is Euclidean, not per axis.
    corner = (330 - 10 / math.sqrt(2) - 112.5, 240 - 10 / math.sqrt(2) - 45)
    for shift, hit in ((-0.01, False), (0.01, True)):
        path = step_motion(p, pose(corner[0] + shift, corner[1] + shift, 0), torch.tensor([[2, 5]]))
        assert bool(contact_along(p, path)[0]) is hit
