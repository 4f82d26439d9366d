"""SPEC §2 observation: the exact 8-sector sensor and the goal angle."""

import math

import pytest
import torch
from helpers import params64, pose

from sosrl.envs.box_pushing import BoxPushingConfig
from sosrl.envs.box_pushing.observation import goal_angle, observe, sensor


def bits(cfg, p):
    return sensor(params64(cfg), p, cfg.sensor_range)[0].tolist()


def test_nothing_in_range():
    assert bits(BoxPushingConfig(obstacles=()), pose(300, 240, 0)) == [0] * 8


def test_left_wall_seen_from_the_right_sectors():
    cfg = BoxPushingConfig(obstacles=())
    # Wall at 100 px: seen within arccos(100/150) = 48.2 degrees of 180: [131.8, 228.2].
    assert bits(cfg, pose(100, 240, 0)) == [0, 0, 1, 1, 1, 1, 0, 0]
    # Sectors turn with the box: at 90 degrees that is [41.8, 138.2] in the box frame.
    assert bits(cfg, pose(100, 240, 90)) == [1, 1, 1, 1, 0, 0, 0, 0]
    # Exactly at the range the wall touches the sectors around 180 degrees only.
    assert bits(cfg, pose(150, 240, 0)) == [0, 0, 0, 1, 1, 0, 0, 0]
    assert bits(cfg, pose(150.001, 240, 0)) == [0] * 8


def test_corner_walls():
    cfg = BoxPushingConfig(obstacles=())
    # Near the top-right corner: right wall at 50 px (within 70.5 deg of 0),
    # top wall at 50 px (within 70.5 deg of 90): sectors spanning [-70.5, 160.5].
    assert bits(cfg, pose(550, 430, 0)) == [1, 1, 1, 1, 0, 0, 1, 1]


def test_obstacle_only():
    cfg = BoxPushingConfig(obstacles=((330.0, 240.0, 10.0),))
    # Disc 30 px ahead, half-angle asin(10/30) = 19.5 degrees around 0.
    assert bits(cfg, pose(300, 240, 0)) == [1, 0, 0, 0, 0, 0, 0, 1]
    # Behind the box when it faces -x.
    assert bits(cfg, pose(300, 240, 180)) == [0, 0, 0, 1, 1, 0, 0, 0]


def test_obstacle_at_the_edge_of_the_range():
    # Centre 159 px away at 22.5 degrees (sector 1 of 8, middle): its near side is at 149 px.
    d = 159.0
    x, y = 300 + d * math.cos(math.radians(22.5)), 240 + d * math.sin(math.radians(22.5))
    near = BoxPushingConfig(obstacles=((x, y, 10.0),))
    assert bits(near, pose(300, 240, 0)) == [1, 0, 0, 0, 0, 0, 0, 0]
    far = BoxPushingConfig(obstacles=((x, y, 8.9),))
    assert bits(far, pose(300, 240, 0)) == [0] * 8


def test_obstacle_and_walls_together():
    cfg = BoxPushingConfig(obstacles=((130.0, 300.0, 10.0),))
    # Left wall as above, plus the disc at 63.4 degrees (half-angle 8.6): sector 1.
    assert bits(cfg, pose(100, 240, 0)) == [0, 1, 1, 1, 1, 1, 0, 0]


def test_disc_covering_the_centre_is_seen_everywhere():
    cfg = BoxPushingConfig(obstacles=((300.0, 240.0, 5.0),))
    assert bits(cfg, pose(301, 240, 0)) == [1] * 8


def brute_force(cfg, poses, n_radial=40, n_angular=24):
    """Sample points in each sector: 1 where a sampled point lies in a wall or a disc."""
    e = poses.shape[0]
    r = torch.linspace(0, cfg.sensor_range, n_radial, dtype=torch.float64)
    a = (torch.arange(8 * n_angular, dtype=torch.float64) + 0.5) * (2 * math.pi / (8 * n_angular))
    ang = poses[:, 2, None] + a  # [E, A]
    px = poses[:, 0, None, None] + r[None, None, :] * torch.cos(ang)[..., None]  # [E, A, R]
    py = poses[:, 1, None, None] + r[None, None, :] * torch.sin(ang)[..., None]
    width, height = cfg.world_size
    hit = (px <= 0) | (px >= width) | (py <= 0) | (py >= height)
    for ox, oy, rad in cfg.obstacles:
        hit |= (px - ox) ** 2 + (py - oy) ** 2 <= rad**2
    return hit.any(-1).reshape(e, 8, n_angular).any(-1).double()  # [E, 8]


def test_agrees_with_sampling_on_random_poses():
    gen = torch.Generator().manual_seed(0)
    cfg = BoxPushingConfig(obstacles=((330.0, 240.0, 10.0), (150.0, 400.0, 30.0), (450, 100, 3)))
    n = 1500
    poses = torch.stack(
        [
            torch.rand(n, generator=gen, dtype=torch.float64) * 600,
            torch.rand(n, generator=gen, dtype=torch.float64) * 480,
            torch.rand(n, generator=gen, dtype=torch.float64) * 2 * math.pi,
        ],
        dim=1,
    )
    exact = sensor(params64(cfg), poses, cfg.sensor_range)
    sampled = brute_force(cfg, poses)
    # A sampled point in a wall or disc proves the sector sees it: never missed by the sensor.
    assert not ((sampled == 1) & (exact == 0)).any()
    # The sampler can miss thin slivers near the sector edges, but rarely.
    assert (sampled != exact).double().mean() < 0.01
    assert 0.1 < exact.mean() < 0.9  # the poses cover both answers


def test_goal_angle_and_s9():
    cfg = BoxPushingConfig()
    p = params64(cfg)
    # Start: facing +y, goal straight ahead along +x: theta_g = 90 degrees, s9 = -0.5.
    start = pose(130, 240, 90)
    assert math.degrees(goal_angle(p, start).item()) == pytest.approx(90)
    obs = observe(p, start, cfg.sensor_range, False)
    assert obs.shape == (1, 9)
    assert obs[0, 8].item() == pytest.approx(-0.5)
    # Goal above the box (direction 90), box facing +x: theta_g = -90 -> 270, s9 = 0.5.
    below = pose(520, 100, 0)
    assert math.degrees(goal_angle(p, below).item()) == pytest.approx(270)
    assert observe(p, below, 150.0, False)[0, 8].item() == pytest.approx(0.5)


def test_distance_input_is_appended():
    cfg = BoxPushingConfig(distance_input=True)
    obs = observe(params64(cfg), pose(130, 240, 90), cfg.sensor_range, True)
    assert obs.shape == (1, 10)
    assert obs[0, 9].item() == pytest.approx(390 / math.hypot(600, 480))


@pytest.mark.parametrize("preset", ["box_pushing_authors", "box_pushing_authors_large"])
def test_the_gridded_point_sensor_lights_what_testing_every_point_lights(preset):
    """Each box tests only the points near its grid cell: the same sectors as against all of
    them, for poses anywhere in the world and beyond its edges."""
    import dataclasses

    from sosrl.envs.box_pushing.dynamics import BoxPushingParams
    from sosrl.experiment import load_config

    cfg = load_config(preset).env
    params = BoxPushingParams.from_config(cfg, "cpu", torch.float32)
    assert params.sensed_grid is not None
    assert params.sensed_grid[0].shape[1] < params.sensed_points.shape[0] / 2  # lists are short
    g = torch.Generator().manual_seed(0)
    e, (w, h) = 5000, cfg.world_size
    pose = torch.stack(
        [
            torch.rand(e, generator=g) * (w + 200) - 100,
            torch.rand(e, generator=g) * (h + 200) - 100,
            (torch.rand(e, generator=g) - 0.5) * 2 * math.pi,
        ],
        -1,
    )
    every_point = dataclasses.replace(params, sensed_grid=None)
    gridded = sensor(params, pose, cfg.sensor_range)
    assert torch.equal(gridded, sensor(every_point, pose, cfg.sensor_range))
    assert 0.1 < gridded.mean() < 0.9  # walls seen and not seen, both
