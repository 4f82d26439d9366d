"""Known answers for the authors' implementation of box-pushing (SPEC §2, its column): their
walls, check points, sensor, goal and collision tests, rewards and outcomes, each computed by
hand from the facts of their code, and each key's default leaving the paper's model as it was."""

import dataclasses
import math

import pytest
import torch

from sosrl.config import ConfigError
from sosrl.envs import Outcome
from sosrl.envs.box_pushing import BoxPushingConfig, BoxPushingEnv
from sosrl.envs.box_pushing.contact import check_points, contact_along, points_collide
from sosrl.envs.box_pushing.dynamics import BoxPushingParams, check_point_offsets, step_motion
from sosrl.envs.box_pushing.layouts import LAYOUTS, authors_wall_points, authors_wide_wall_points
from sosrl.envs.box_pushing.render import render_frame
from sosrl.envs.box_pushing.reward import BoxPushingRewards, reward_and_end
from sosrl.envs.drawing import WALL
from sosrl.experiment import build, load_config


def authors(**env) -> BoxPushingConfig:
    return load_config("box_pushing_authors", [f"env.{k}={v}" for k, v in env.items()]).env


def play(cfg: BoxPushingConfig, moves, n_agents: int = 2):
    """Play ``moves`` (one action per agent each) in one world; the step results."""
    env = BoxPushingEnv(1, n_agents, cfg, dtype=torch.float64, seed=0)
    td, out = env.reset(), []
    for move in moves:
        td["agents", "action"] = torch.tensor([move])
        td = env.step(td)["next"]
        out.append(td.clone())
        if td["done"].any():
            break
    return env, out


def test_the_authors_walls_are_160_samples_of_seven_walls():
    points = authors_wall_points()
    assert len(points) == 160
    top = [p for p in points if p[1] == 24]
    bottom = [p for p in points if p[1] == 456]
    left = [p for p in points if p[0] == 20 and 24 < p[1] < 456]
    corridor = [p for p in points if p[0] > 450]
    funnel = [p for p in points if 300 < p[0] <= 450]
    # Every 10th pixel of the walls' pixels in turn (281, 281, 431, 150, 150, 150, 150 long):
    # each wall's samples start where the count across the seams falls.
    assert [p[0] for p in top] == list(range(20, 301, 10))
    assert [p[0] for p in bottom] == list(range(29, 300, 10))
    assert [p[1] for p in left] == list(range(33, 454, 10))
    assert len(funnel) == 30 and len(corridor) == 30
    assert (308.0, 29.0) in funnel and (448.0, 118.0) in funnel  # y = floor(16x/25 - 168)
    assert (308.0, 450.0) in funnel and (448.0, 361.0) in funnel  # y = floor(-16x/25 + 648)
    assert {p[1] for p in corridor} == {120.0, 360.0}
    assert min(p[0] for p in corridor) == 458 and max(p[0] for p in corridor) == 598
    assert max(p[0] for p in points) < 600  # no wall closes the corridor


def test_the_authors_wide_walls_are_their_older_backgrounds_samples():
    points = authors_wide_wall_points()
    assert len(points) == len(set(points)) == 868
    # Their list after column 0 is [(0, 24), (0, 456)]; after column 1 four more entries
    # (positions 2-5); after column 2 the top wall's three pixels, then the bottom wall's
    # (positions 6-11): position 10 is the bottom wall's second pixel, (1, 456).
    assert points[:2] == ((0.0, 24.0), (1.0, 456.0))
    top = {x for x, y in points if y == 24 and x <= 300}
    bottom = {x for x, y in points if y == 456 and x <= 300}
    assert min(top) == 0 and max(top) <= 300 and min(bottom) <= 5 and max(bottom) <= 300
    funnel = [(x, y) for x, y in points if 300 < x < 450]
    # y = 0.4x - 96 and y = -0.4x + 576 hold a whole pixel at every 5th column only.
    assert all(x % 5 == 0 and y in (0.4 * x - 96, -0.4 * x + 576) for x, y in funnel)
    assert len(funnel) == 43 and (305.0, 454.0) in funnel and (440.0, 80.0) in funnel
    corridor = [(x, y) for x, y in points if x >= 450]
    assert {y for _, y in corridor} == {84.0, 396.0}  # 312 px apart: the upright 225 box fits
    assert min(x for x, _ in corridor) <= 455 and max(x for x, _ in corridor) < 600
    assert {x for x, y in points if 24 < y < 456 and x < 300} == {20.0}  # the left wall
    assert LAYOUTS["authors_wide"]["wall_points"] == points


def test_the_authors_box_has_their_24_check_points():
    offsets = check_point_offsets((75.0, 30.0), (9, 3))
    along = [75, 56, 37, 18, 0, -18, -37, -56, -75]  # 75 - 18.75 k, truncated towards zero
    expected = [(x, 30) for x in along] + [(x, -30) for x in along]
    expected += [(75, y) for y in (-15, 0, 15)] + [(-75, y) for y in (-15, 0, 15)]
    assert offsets == [(float(x), float(y)) for x, y in expected]


def test_the_authors_start_observation():
    env, _ = play(authors(), [])
    obs = env.reset()["agents", "observation"][0, 0].tolist()
    # The sensor's axis is the box's width axis, pointing at the goal: the left wall (x = 20,
    # 100 px behind) lies within 150 px at 180° ± 48.2°, sectors 2-5; the obstacle's centre is
    # exactly 150 px ahead, not within (strictly) 150; the goal straight ahead: (0 - 180)/180.
    assert obs == [0, 0, 1, 1, 1, 1, 0, 0, -1]


def test_one_push_towards_the_goal_sees_the_obstacle_straight_ahead():
    # Actions 0 and 1 together push the upright box 10 px along +x without turning it.
    _, (td,) = play(authors(), [(0, 1)])
    assert td["info", "box_pose"][0].tolist() == pytest.approx([130.0, 240.0, math.pi / 2])
    obs = td["agents", "observation"][0, 0].tolist()
    # Obstacle centre 140 px straight ahead: sector 0 alone (half-open sectors). The left wall
    # 110 px behind, within 150 px where |dy| < 102: its points at y = 143..333 lie at angles
    # 138.6°-221.4° (sectors 3 and 4); the goal straight ahead.
    assert obs == [1, 0, 0, 1, 1, 0, 0, 0, -1]
    # R = 0.2 · (330 - 320) · C_d + 0.1 · (cos 0 - 0.98), C_d = 2.5 (their logged training's).
    assert td["agents", "reward"][0, 0].item() == pytest.approx(0.2 * 10 * 2.5 + 0.1 * 0.02)
    # Their older code's C_d = 1 (the ablation's old_distance_scale).
    _, (old,) = play(authors(distance_scale=1.0), [(0, 1)])
    assert old["agents", "reward"][0, 0].item() == pytest.approx(0.2 * 10 + 0.1 * 0.02)


def test_the_rotation_reward_of_the_authors_is_the_boxs_own_turn():
    # Actions 1 and 4 turn the box -10° in place: R_dis = 0, R_rot = cos 10° - 0.98.
    _, (td,) = play(authors(), [(1, 4)])
    assert td["agents", "reward"][0, 0].item() == pytest.approx(
        0.1 * (math.cos(math.radians(10)) - 0.98)
    )
    # The paper's text takes the goal angle's change; in place, the same turn.
    _, (td,) = play(authors(rotation_reward="goal_angle"), [(1, 4)])
    assert td["agents", "reward"][0, 0].item() == pytest.approx(
        0.1 * (math.cos(math.radians(10)) - 0.98)
    )
    # A push aside (box frame +y: world -x here) changes the goal angle, not the heading.
    _, (td,) = play(authors(), [(3, 4)])
    assert td["info", "reward_rotation"][0].item() == pytest.approx(0.1 * 0.02)
    _, (td,) = play(authors(rotation_reward="goal_angle"), [(3, 4)])
    assert td["info", "reward_rotation"][0].item() == pytest.approx(0.1 * 0.02)  # on the axis


def test_goal_bearing_signs():
    # Actions 0 and 3 turn the box +10° in place: its width axis points 10° above the goal.
    _, (td,) = play(authors(), [(0, 3)])
    assert td["agents", "observation"][0, 0, 8].item() == pytest.approx((350 - 180) / 180)
    _, (td,) = play(authors(goal_bearing="box_to_goal"), [(0, 3)])
    assert td["agents", "observation"][0, 0, 8].item() == pytest.approx((10 - 180) / 180)


def test_check_points_against_wall_points_leak_between_samples():
    params = BoxPushingParams.from_config(authors(), "cpu", torch.float64)

    def hit(x, y):
        return bool(points_collide(params, torch.tensor([[[x, y]]], dtype=torch.float64)))

    assert not hit(20, 38)  # 5 px from both (20, 33) and (20, 43): not strictly within 5
    assert hit(20, 37)  # 4 px from (20, 33)
    assert not hit(21, 38)  # sqrt(26) px
    assert not hit(285, 240)  # 15 px from the obstacle's centre: not strictly within
    assert hit(284.9, 240)
    assert not hit(30, 1000)  # off the world: only the wall points are walls


def test_check_points_miss_an_obstacle_the_box_engulfs():
    # Ten agents, five pairs of (0, 1): 50 px along +x a step. After three steps the box
    # (60 px wide) sits on the obstacle's centre; no check point lies within 15 px of it.
    moves = [(0, 1) * 5] * 3
    _, steps = play(authors(), moves, n_agents=10)
    assert [int(td["info", "outcome"][0]) for td in steps] == [0, 0, 0]
    assert steps[-1]["info", "box_pose"][0, 0].item() == pytest.approx(270.0)
    # The outline along the path touches it during the third step: its front edge goes from
    # 220 + 30 = 250 to 300, past the disc's near side at 255.
    _, steps = play(authors(collision_test="path"), moves, n_agents=10)
    assert [int(td["info", "outcome"][0]) for td in steps] == [0, 0, Outcome.COLLISION]


def test_the_goal_test_of_check_points_is_strict_and_at_the_end_pose():
    cfg = authors()
    params = BoxPushingParams.from_config(cfg, "cpu", torch.float64)
    # Upright box, width 60: its front check points at x = cx + 30.
    for cx, expected in ((435.0, False), (435.5, True)):
        start = torch.tensor([[cx - 10, 240.0, math.pi / 2]], dtype=torch.float64)
        path = step_motion(params, start, torch.tensor([[0, 1]]))
        points = check_points(params, path.end())
        assert points[0, :, 0].max().item() == pytest.approx(cx + 30)
        assert bool(contact_along(params, path)[1]) is expected


def test_a_goal_and_a_collision_in_one_step():
    p = torch.tensor([[470.0, 300.0, 0.0]], dtype=torch.float64)
    yes = torch.tensor([True])
    for rule, outcome, goal in (("success", Outcome.SUCCESS, 540.0), ("collision", 2, 0.0)):
        cfg = authors(goal_and_collision=rule)
        rewards = BoxPushingRewards.of([cfg], "cpu", torch.float64)
        params = BoxPushingParams.from_config(cfg, "cpu", torch.float64)
        r = reward_and_end(rewards, params, p, p, yes, yes, torch.tensor([3]))
        assert r.outcome.item() == outcome and r.terminated.item()
        assert r.components["goal"].item() == pytest.approx(goal)  # 0.6 · 900
        assert r.components["collision"].item() == pytest.approx(-90.0)  # 0.1 · -900


def test_a_scripted_route_through_the_funnel_with_the_authors_tests():
    # Flat (9 turns of -10°), 60 px aside, then 28 steps of 10 px: the front at 475 > 465.
    moves = [(1, 4)] * 9 + [(3, 4)] * 6 + [(5, 5)] * 28
    _, steps = play(authors(), moves)
    assert len(steps) == len(moves)
    assert int(steps[-1]["info", "outcome"][0]) == Outcome.SUCCESS
    assert steps[-1]["info", "box_pose"][0].tolist() == pytest.approx([400, 300, 0], abs=1e-9)
    # Straight on at the obstacle: the front check points come within 15 px of its centre.
    # At x = 220 the front is 20 px away; at 230, its point (260, 240) is 10 px away.
    _, steps = play(authors(), [(0, 1)] * 12)
    assert len(steps) == 11 and int(steps[-1]["info", "outcome"][0]) == Outcome.COLLISION
    assert steps[-1]["info", "box_pose"][0, 0].item() == pytest.approx(230.0)


def test_the_authors_layout_draws_its_wall_points_and_no_edges():
    cfg = authors()
    frame = render_frame(cfg, (*cfg.box_start[:2], math.pi / 2))
    height = frame.shape[0]

    def walls_near(x, y):  # wall-coloured pixels within 2 px of the world point (x, y)
        window = frame[height - y - 2 : height - y + 3, max(x - 2, 0) : x + 3]
        return int((window == WALL).all(axis=-1).sum())

    assert walls_near(20, 243) > 0  # the left wall's point (20, 243)
    assert walls_near(20, 238) == 0  # between two of its points
    assert walls_near(599, 240) == 0  # no right edge


def test_defaults_keep_the_papers_model():
    default = load_config("box_pushing").env
    assert default.walls == "edges" and default.wall_points == ()
    assert (default.goal_test, default.collision_test) == ("outline", "path")
    assert (default.sensor_obstacles, default.sensor_heading) == ("extent", 0.0)
    assert (default.goal_bearing, default.rotation_reward) == ("box_to_goal", "goal_angle")
    assert default.goal_and_collision == "collision"


def test_a_saved_authors_config_leaves_out_its_layouts_wall_points():
    from sosrl.experiment import resolved

    data = resolved(load_config("box_pushing_authors"))
    assert "wall_points" not in data["env"] and data["env"]["layout"] == "authors"
    assert build(data).env == load_config("box_pushing_authors").env
    assert LAYOUTS["default"]["walls"] == "edges"


@pytest.mark.parametrize(
    ("override", "field"),
    [
        ({"walls": "points", "wall_points": []}, "env.wall_points"),
        ({"wall_tolerance": 0}, "env.wall_tolerance"),
        ({"check_points": [1, 3]}, "env.check_points"),
        ({"layout": "authors", "wall_points": [[120, 240]]}, "env.box_start"),
        ({"goal_test": "centre"}, "env.goal_test"),
    ],
)
def test_bad_authors_keys_are_refused_by_name(override, field):
    with pytest.raises(ConfigError) as err:
        build({"task": "box_pushing", "env": override})
    assert err.value.field == field


def test_the_gridded_wall_test_equals_the_test_against_every_wall_point():
    params = BoxPushingParams.from_config(authors(), "cpu", torch.float32)
    walls = params.wall_points
    gen = torch.Generator().manual_seed(0)
    spread = torch.rand(2000, 24, 2, generator=gen) * torch.tensor([640.0, 520.0]) - 20.0
    # And points at 5 px (the tolerance, to rounding) from every wall point, all around it.
    turn = torch.linspace(0.0, 2.0 * math.pi, 24)
    ring = walls[:, None, :] + 5.0 * torch.stack((torch.cos(turn), torch.sin(turn)), dim=-1)
    ring = ring.reshape(-1, 1, 2)  # one point a world
    for points in (spread, ring):
        dx = points[..., 0, None] - walls[:, 0]
        dy = points[..., 1, None] - walls[:, 1]
        expected = ((dx * dx + dy * dy).amin(-1) < 25.0).any(-1)
        ox, oy = points[..., 0] - 270.0, points[..., 1] - 240.0
        expected |= (ox * ox + oy * oy < 225.0).any(-1)
        assert torch.equal(points_collide(params, points), expected)
    assert 0 < int(points_collide(params, ring).sum()) < len(ring)


def test_every_contact_variant_has_its_test_and_a_misspelt_variant_is_refused():
    from typing import get_args

    from sosrl.envs.box_pushing.config import CollisionTest, GoalTest
    from sosrl.envs.box_pushing.contact import COLLISION_TESTS, GOAL_TESTS

    assert set(COLLISION_TESTS) == set(get_args(CollisionTest))
    assert set(GOAL_TESTS) == set(get_args(GoalTest))
    params = BoxPushingParams.from_config(authors(), "cpu", torch.float64)
    for field in ("collision_test", "goal_test", "sensor_obstacles", "goal_bearing"):
        with pytest.raises(ValueError, match=f"^{field} must be one of"):
            dataclasses.replace(params, **{field: "check_point"})
    rewards = BoxPushingRewards.of([authors()], "cpu", torch.float64)
    for field in ("rotation_reward", "goal_and_collision"):
        with pytest.raises(ValueError, match=f"^{field} must be one of"):
            dataclasses.replace(rewards, **{field: "headings"})
