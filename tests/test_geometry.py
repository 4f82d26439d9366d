"""Shared geometry: the exact sector test for boxes, checked against sampling."""

import math

import torch

from sosrl.envs.geometry import (
    box_corners,
    box_targets,
    sector_hits,
    sector_matrix,
    wall_targets,
)


def to_box_frame(points, pose):
    """World points ``[..., 2]`` into the frame of ``pose`` ``[..., 3]`` (broadcast)."""
    cos, sin = torch.cos(pose[..., 2]), torch.sin(pose[..., 2])
    dx = points[..., 0] - pose[..., 0]
    dy = points[..., 1] - pose[..., 1]
    return torch.stack((cos * dx + sin * dy, -sin * dx + cos * dy), dim=-1)


def sampled_hits(corners_local, n_sectors, radius, n_radial=50, n_angular=20):
    """1 where a sampled point of a sector lies inside the box (convex polygon test)."""
    e = corners_local.shape[0]
    r = torch.linspace(0, radius, n_radial, dtype=torch.float64)
    a = (torch.arange(n_sectors * n_angular, dtype=torch.float64) + 0.5) * (
        2 * math.pi / (n_sectors * n_angular)
    )
    pts = torch.stack((torch.cos(a)[:, None] * r, torch.sin(a)[:, None] * r), -1)  # [A, R, 2]
    p = corners_local[:, None, None]  # [E, 1, 1, 4, 2]
    q = p.roll(-1, dims=-2)
    rel = pts[None, :, :, None, :] - p
    edge = q - p
    cross = edge[..., 0] * rel[..., 1] - edge[..., 1] * rel[..., 0]  # [E, A, R, 4]
    inside = (cross >= 0).all(-1) | (cross <= 0).all(-1)
    return inside.any(-1).reshape(e, n_sectors, n_angular).any(-1).double()  # [E, S]


def test_box_sectors_agree_with_sampling():
    g = torch.Generator().manual_seed(0)
    n = 300
    sensor = torch.stack(
        [
            torch.rand(n, generator=g, dtype=torch.float64) * 800,
            torch.rand(n, generator=g, dtype=torch.float64) * 800,
            torch.rand(n, generator=g, dtype=torch.float64) * 2 * math.pi,
        ],
        1,
    )
    target = torch.tensor([560.0, 400.0, 0.3], dtype=torch.float64)
    corners = box_corners(target[None], (30.0, 105.0)).expand(n, 4, 2)
    local = to_box_frame(corners, sensor[:, None, :])
    vx, vy, tau = box_targets(local[..., 0].T, local[..., 1].T, 24, 200.0)
    exact = sector_hits(vx, vy, tau, sector_matrix(24, vx))
    sampled = sampled_hits(local, 24, 200.0)
    assert not ((sampled == 1) & (exact == 0)).any()  # a sampled point inside proves a hit
    assert (sampled != exact).double().mean() < 0.01
    assert 0.02 < exact.mean() < 0.5


def test_box_sector_cases():
    m = sector_matrix(24, torch.zeros((), dtype=torch.float64))

    def hits(cx, cy, angle, a=30.0, b=105.0):
        corners = box_corners(torch.tensor([[cx, cy, angle]], dtype=torch.float64), (a, b))[0]
        return sector_hits(*box_targets(corners[:, :1], corners[:, 1:], 24, 200.0), m)[0].tolist()

    assert hits(0, 0, 0) == [1.0] * 24  # the sensor inside the box
    assert hits(300, 0, 0) == [0.0] * 24  # out of range: nearest side 270 px away
    ahead = hits(150, 0, 0)  # nearest side at 120 px, spanning ±105 px: sectors around 0°
    assert ahead[0] == 1 and ahead[23] == 1 and ahead[12] == 0
    lit = [k for k, v in enumerate(ahead) if v]
    # Corners at (120, ±105) are within 200 px: half-angle atan(105/120) = 41.2 degrees.
    assert lit == [0, 1, 2, 21, 22, 23]


def test_nearest_walls_light_the_same_sectors_as_all_four():
    g = torch.Generator().manual_seed(1)
    n = 4000
    x, y = torch.rand(2, n, generator=g, dtype=torch.float64) * torch.tensor([[800.0], [600.0]])
    theta = torch.rand(n, generator=g, dtype=torch.float64) * 2 * math.pi
    cos, sin = torch.cos(theta), torch.sin(theta)
    m = sector_matrix(24, x)
    args = (x, y, cos, sin, (800.0, 600.0), 24, 250.0)
    nearest = wall_targets(*args)
    assert nearest[0].shape == (2, n)  # the world is at least 2R in both directions
    four = sector_hits(*wall_targets(*args, all_walls=True), m)
    assert torch.equal(sector_hits(*nearest, m), four)
    assert 0.05 < four.mean() < 0.95
