"""Batched planar geometry shared by the environments: poses, boxes, discs and sensor sectors.

All functions are pure and broadcast over leading dimensions. A pose is ``[..., 3]`` holding
``(x, y, theta)`` in world pixels and radians, y up, angles counter-clockwise from +x
(SPEC, "Coordinates"). A box is a rectangle centred on its pose with half-extents ``(a, b)``
along its own x and y axes.

Sensor sectors (SPEC §2 observation, §3 observation) are circular sectors of radius ``R``
around the box centre; sector ``k`` of ``S`` covers box-frame angles ``[k·2π/S, (k+1)·2π/S)``.
The hit tests below are exact: a sector "sees" a shape when the closed sector and the shape share
at least one point (the half-open boundary only matters on a set of measure zero).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from sosrl.envs.masks import above_zero, at_least_zero, blend

TWO_PI = 2.0 * math.pi


WHOLE_VECTORS = 64
"""Elements a tensor is padded to a multiple of for :func:`atan2`: whole SIMD steps on any
CPU's vector width (AVX2 or AVX-512, float32 or float64)."""


def atan2(y: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """``torch.atan2(y, x)`` (broadcast), whose every element is computed the same way wherever
    it lies in the tensor.

    Why: on a CPU, ``torch.atan2`` takes its vector kernel for whole SIMD steps and a scalar one
    for the elements left over at the end, and the two differ in the last bit. A world's angles
    would then depend on how many worlds the env holds (its position against the tensor's end),
    and one run's training on how many runs share the tensors. Padding the inputs to whole
    steps (:data:`WHOLE_VECTORS`) sends every element through the vector kernel. Elsewhere
    (CUDA, under ``torch.compile``) this is plain ``torch.atan2``.
    """
    if y.device.type != "cpu" or torch.compiler.is_compiling():
        return torch.atan2(y, x)
    y, x = torch.broadcast_tensors(y, x)
    shape, n = y.shape, y.numel()
    pad = -n % WHOLE_VECTORS
    if pad == 0 and y.is_contiguous() and x.is_contiguous():
        return torch.atan2(y, x)
    out = torch.atan2(F.pad(y.reshape(-1), (0, pad)), F.pad(x.reshape(-1), (0, pad)))
    return out[:n].view(shape)


def wrap_angle(angle: torch.Tensor) -> torch.Tensor:
    """Wrap angles to ``(-π, π]``."""
    return math.pi - torch.remainder(math.pi - angle, TWO_PI)


def to_world(local: torch.Tensor, pose: torch.Tensor) -> torch.Tensor:
    """Box-frame points ``[M, 2]`` placed at poses ``[..., 3]``: world points ``[..., M, 2]``."""
    cos = torch.cos(pose[..., 2])[..., None]
    sin = torch.sin(pose[..., 2])[..., None]
    x = pose[..., 0, None] + cos * local[:, 0] - sin * local[:, 1]
    y = pose[..., 1, None] + sin * local[:, 0] + cos * local[:, 1]
    return torch.stack((x, y), dim=-1)


def box_corners(pose: torch.Tensor, half_extents: tuple[float, float]) -> torch.Tensor:
    """Corners ``[..., 4, 2]`` of the box at ``pose`` ``[..., 3]``, counter-clockwise."""
    a, b = half_extents
    return to_world(pose.new_tensor([[a, b], [-a, b], [-a, -b], [a, -b]]), pose)


def box_reach(
    cos: torch.Tensor, sin: torch.Tensor, half_extents: tuple[float, float]
) -> tuple[torch.Tensor, torch.Tensor]:
    """Half-width and half-height of the axis-aligned hull of boxes at angles with ``cos, sin``.

    The outline's corner x-coordinates span ``cx ± (a·|cos θ| + b·|sin θ|)``, and likewise in y.
    """
    a, b = half_extents
    abs_cos, abs_sin = cos.abs(), sin.abs()
    return a * abs_cos + b * abs_sin, a * abs_sin + b * abs_cos


def point_box_sqdist(
    px: float,
    py: float,
    x: torch.Tensor,
    y: torch.Tensor,
    cos: torch.Tensor,
    sin: torch.Tensor,
    half_extents: tuple[float, float],
) -> torch.Tensor:
    """Squared distance from the world point ``(px, py)`` to boxes at ``(x, y, θ)`` (any shape).

    ``cos`` and ``sin`` are those of the boxes' angles; the distance is 0 inside a box.
    """
    dx, dy = px - x, py - y
    qx = ((cos * dx + sin * dy).abs() - half_extents[0]).clamp_min(0.0)
    qy = ((cos * dy - sin * dx).abs() - half_extents[1]).clamp_min(0.0)
    return qx * qx + qy * qy


def overlap_gap(
    x: torch.Tensor,
    y: torch.Tensor,
    cos: torch.Tensor,
    sin: torch.Tensor,
    half: tuple[float, float],
    other: tuple[float, float, float],
    other_half: tuple[float, float],
) -> torch.Tensor:
    """How far boxes at ``(x, y)`` with angles of ``cos, sin`` (any shape) are from touching the
    box at ``other`` ``(x, y, θ)``: ``<= 0`` where they touch.

    Separating-axis test on the four edge normals of the two rectangles: the gap is the largest
    of the four projections' separations; the boxes touch unless one axis separates them.
    """
    ox, oy, otheta = other
    dx, dy = ox - x, oy - y
    c2, s2 = math.cos(otheta), math.sin(otheta)
    a1, b1 = half
    a2, b2 = other_half
    # Relative rotation: |cos| and |sin| of (θ2 − θ1).
    acr, asr = (cos * c2 + sin * s2).abs(), (cos * s2 - sin * c2).abs()
    # Axes of box 1 (its x and y), then of box 2.
    gap = (cos * dx + sin * dy).abs() - (a1 + a2 * acr + b2 * asr)
    gap = torch.maximum(gap, (cos * dy - sin * dx).abs() - (b1 + a2 * asr + b2 * acr))
    gap = torch.maximum(gap, (c2 * dx + s2 * dy).abs() - (a2 + a1 * acr + b1 * asr))
    return torch.maximum(gap, (c2 * dy - s2 * dx).abs() - (b2 + a1 * asr + b1 * acr))


def sector_matrix(n_sectors: int, like: torch.Tensor) -> torch.Tensor:
    """``[S, 3]``: rows ``(cos φ_k, sin φ_k, −1)``, the sectors' unit mid-directions (box frame).

    ``φ_k = (k + ½)·2π/S``. Times a target column ``(vx, vy, τ)`` this gives ``v·m_k − τ``, the
    score that :func:`sector_hits` compares with 0.
    """
    phi = (torch.arange(n_sectors, dtype=like.dtype, device=like.device) + 0.5) * (
        TWO_PI / n_sectors
    )
    return torch.stack((torch.cos(phi), torch.sin(phi), -torch.ones_like(phi)), dim=-1)


def sector_hits(
    vx: torch.Tensor, vy: torch.Tensor, threshold: torch.Tensor, matrix: torch.Tensor
) -> torch.Tensor:
    """Which sectors see any of ``T`` targets: ``[T, E]`` each → ``[E, S]`` floats in {0, 1}.

    A target is a box-frame vector ``v`` and a threshold ``τ``: it lies in sector ``k`` when
    ``v·m_k >= τ``, ``m_k`` the sector's unit mid-direction (see :func:`wall_targets` and
    :func:`disc_targets` for the exact thresholds). ``matrix`` is :func:`sector_matrix`. The
    inputs keep worlds last and contiguous for their arithmetic; the scores broadcast to
    ``[T, E, S]``, so the result comes back worlds first, the layout of an observation. They are
    elementwise rather than one matrix product: a CPU's matrix product rounds a row by a kernel
    chosen for the whole product's size, so a world's sectors would depend on how many worlds
    are scored beside it.
    """
    score = torch.addcmul(-threshold[..., None], vx[..., None], matrix[:, 0])
    score = torch.addcmul(score, vy[..., None], matrix[:, 1])  # v·m_k − τ: [T, E, S]
    best = score.amax(dim=0)  # [E, S]
    return (best.sign() + 1.0).clamp_max(1.0)  # 1 where best >= 0, else 0


def wall_targets(
    x: torch.Tensor,
    y: torch.Tensor,
    cos: torch.Tensor,
    sin: torch.Tensor,
    world_size: tuple[float, float],
    n_sectors: int,
    radius: float,
    *,
    all_walls: bool = False,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Sector targets ``(vx, vy, τ)``, each ``[W, E]``, for the walls of the world.

    Walls: right (x >= W), left (x <= 0), top (y >= H), bottom (y <= 0); ``v`` is a wall's
    outward normal in the box frame of the poses ``(x, y, θ)`` ``[E]`` (given as cos, sin).
    The disc of radius ``R`` around the centre meets a wall at distance ``d`` in the directions
    within ``β = arccos(d/R)`` of its normal, so the sector of half-width ``h = π/S`` around
    ``m_k`` sees it iff ``v·m_k >= cos(h + β)`` (never when ``d > R``, always when ``h + β >= π``).

    When the world is at least ``2R`` wide and high, a centre inside it is within ``R`` of at
    most one wall of each pair, the nearer one, so only those two are returned (``W = 2``:
    the nearer of right / left, then of top / bottom); otherwise, or with ``all_walls``, all
    four (``W = 4``). Both give the same sector hits.
    """
    width, height = world_size
    half = math.pi / n_sectors
    if not all_walls and min(width, height) >= 2.0 * radius:
        # +1 for the right (top) wall, −1 for the left (bottom) one: its normal's sign.
        side_x = at_least_zero(x - 0.5 * width) * 2.0 - 1.0
        side_y = at_least_zero(y - 0.5 * height) * 2.0 - 1.0
        vx = torch.stack((side_x * cos, side_y * sin))
        vy = torch.stack((-side_x * sin, side_y * cos))
        g = torch.stack((torch.minimum(x, width - x), torch.minimum(y, height - y))) / radius
    else:
        vx = torch.stack((cos, -cos, sin, -sin))
        vy = torch.stack((-sin, sin, cos, -cos))
        g = torch.stack((width - x, x, height - y, y)) / radius  # [4, E]
    tau = g * math.cos(half) - torch.sqrt((1.0 - g * g).clamp_min(0.0)) * math.sin(half)
    tau = blend(above_zero(g - 1.0), 2.0, tau)
    tau = blend(at_least_zero(-math.cos(half) - g), -2.0, tau)
    return vx, vy, tau


def disc_targets(
    x: torch.Tensor,
    y: torch.Tensor,
    cos: torch.Tensor,
    sin: torch.Tensor,
    discs: torch.Tensor,
    n_sectors: int,
    radius: float,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Sector targets ``(vx, vy, τ)``, each ``[K, E]``, for disc obstacles ``[K, 3]`` (x, y, r).

    ``v`` is the box-frame vector from the centre to the disc's centre (length ρ). The part of a
    disc within ``R`` of the centre spans the directions within ``γ`` of ``v``: ``sin γ = r/ρ``
    where the tangent points lie within ``R`` (``ρ² - r² <= R²``), else the angle at which the
    two circles cross, ``cos γ = (ρ² + R² - r²)/(2ρR)``. A sector sees the disc iff
    ``v·m_k >= ρ·cos(h + γ)``; always when ``ρ <= r``, never when ``ρ - r > R``.
    """
    dx = discs[:, 0, None] - x  # [K, E]
    dy = discs[:, 1, None] - y
    r = discs[:, 2, None]  # [K, 1]
    vx = cos * dx + sin * dy
    vy = cos * dy - sin * dx
    rho2 = vx * vx + vy * vy
    rho = torch.sqrt(rho2)
    ch, sh = math.cos(math.pi / n_sectors), math.sin(math.pi / n_sectors)
    tangent = ch * torch.sqrt((rho2 - r * r).clamp_min(0.0)) - sh * r
    cos_cross = ((rho2 + radius**2 - r * r) / (2.0 * radius * rho.clamp_min(1e-12))).clamp(-1, 1)
    crossing = rho * (ch * cos_cross - sh * torch.sqrt(1.0 - cos_cross * cos_cross))
    tau = torch.where(rho2 - r * r <= radius**2, tangent, crossing)
    tau = torch.where(rho - r > radius, rho + 1.0, tau)
    tau = torch.where(rho <= r, -rho - 1.0, tau)
    return vx, vy, tau


def point_sectors(
    x: torch.Tensor,
    y: torch.Tensor,
    cos: torch.Tensor,
    sin: torch.Tensor,
    points: torch.Tensor,
    n_sectors: int,
    radius: float,
) -> torch.Tensor:
    """Which sectors see any of the single points ``[P, 2]``: ``[E, S]`` floats in {0, 1}.

    A point strictly within ``R`` of the centre lies in the one sector ``floor(φ / (2π/S))`` of
    its sensor-frame angle ``φ`` in ``[0, 2π)``: half-open sectors, as the authors bin their
    points (a point straight ahead, ``φ = 0``, lights sector 0 alone). The range test compares
    squares, exact for whole-pixel distances (a point at exactly ``R`` is out).
    """
    dx = points[:, 0, None] - x  # [P, E]
    dy = points[:, 1, None] - y
    return _binned(dx.T, dy.T, cos[:, None], sin[:, None], n_sectors, radius)


def point_sectors_near(
    x: torch.Tensor,
    y: torch.Tensor,
    cos: torch.Tensor,
    sin: torch.Tensor,
    lists: torch.Tensor,
    grid: tuple[float, float, float, int, int],
    n_sectors: int,
    radius: float,
) -> torch.Tensor:
    """:func:`point_sectors` of the points gridded by :func:`points_near_cells` (with
    ``tolerance = radius``): each box's centre tests only the list of its grid cell ``[K, 2]``,
    which holds every point within ``radius`` of it (the others, and the padding, are out of
    range, so they light nothing). The same sectors, computed point by point alike."""
    x0, y0, cell, nx, ny = grid
    i = ((x - x0) / cell).floor().clamp(0, nx - 1).long()
    j = ((y - y0) / cell).floor().clamp(0, ny - 1).long()
    near = lists[i * ny + j]  # [E, K, 2]
    dx, dy = near[..., 0] - x[:, None], near[..., 1] - y[:, None]
    return _binned(dx, dy, cos[:, None], sin[:, None], n_sectors, radius)


def _binned(
    dx: torch.Tensor,
    dy: torch.Tensor,
    cos: torch.Tensor,
    sin: torch.Tensor,
    n_sectors: int,
    radius: float,
) -> torch.Tensor:
    """``[E, S]``: the sectors lit by points at offsets ``(dx, dy)`` ``[E, P]`` from each box
    centre, the sensor's axis at ``(cos, sin)`` ``[E, 1]`` (see :func:`point_sectors`)."""
    vx = cos * dx + sin * dy
    vy = cos * dy - sin * dx
    angle = torch.remainder(atan2(vy, vx), TWO_PI)
    index = (angle * (n_sectors / TWO_PI)).floor().clamp(0, n_sectors - 1).long()
    seen = (dx * dx + dy * dy < radius**2).to(dx.dtype)  # [E, P]
    hits = dx.new_zeros(dx.shape[0], n_sectors)
    return hits.scatter_reduce_(1, index, seen, reduce="amax")


FAR = 1e9
"""A coordinate no query point comes near: the padding of :func:`points_near_cells`' lists."""


def points_near_cells(
    points: torch.Tensor, tolerance: float, cell: float
) -> tuple[torch.Tensor, tuple[float, float, float, int, int]]:
    """A grid over fixed points ``[P, 2]`` for "is any point strictly within ``tolerance``?"
    queries: per cell of side ``cell``, the points within ``tolerance`` of it, padded to the
    longest list with points at :data:`FAR`.

    Returns the lists ``[cells, K, 2]`` and the grid ``(x0, y0, cell, nx, ny)``; cell ``(i, j)``
    covers ``[x0 + i·cell, x0 + (i+1)·cell] × [y0 + j·cell, ...]`` and is row ``i·ny + j``. The
    grid reaches ``tolerance + cell`` beyond the points, so a query outside it, clamped into a
    border cell, is farther than ``tolerance`` from every point: a query's own cell's list
    holds every point within ``tolerance`` of it, and the test on that list alone is exact
    (:func:`near_points`).
    """
    pts = points.double()
    margin = tolerance + cell
    x0, y0 = float(pts[:, 0].min()) - margin, float(pts[:, 1].min()) - margin
    nx = math.ceil((float(pts[:, 0].max()) + margin - x0) / cell)
    ny = math.ceil((float(pts[:, 1].max()) + margin - y0) / cell)
    lo_x = x0 + cell * torch.arange(nx, dtype=torch.float64, device=pts.device)
    lo_y = y0 + cell * torch.arange(ny, dtype=torch.float64, device=pts.device)
    # Distance from each point to each cell's rectangle, [nx, ny, P]; a little slack keeps
    # every point at exactly ``tolerance`` (rounding) in the list: the test itself is exact.
    gx = (lo_x[:, None] - pts[:, 0]).clamp_min(0) + (pts[:, 0] - lo_x[:, None] - cell).clamp_min(0)
    gy = (lo_y[:, None] - pts[:, 1]).clamp_min(0) + (pts[:, 1] - lo_y[:, None] - cell).clamp_min(0)
    near = (gx[:, None, :] ** 2 + gy[None, :, :] ** 2) <= (tolerance + 1e-6) ** 2
    near = near.reshape(nx * ny, -1)  # [cells, P]
    longest = max(1, int(near.sum(-1).max()))
    lists = torch.full((nx * ny, longest, 2), FAR, dtype=points.dtype, device=points.device)
    # Each cell's near points in the points' order, at slots 0, 1, ... of its list.
    cells, which = near.nonzero(as_tuple=True)
    slots = near.long().cumsum(-1)[cells, which] - 1
    lists[cells, slots] = points[which]
    return lists, (x0, y0, cell, nx, ny)


def near_points(
    px: torch.Tensor,
    py: torch.Tensor,
    lists: torch.Tensor,
    grid: tuple[float, float, float, int, int],
    tolerance: float,
) -> torch.Tensor:
    """Whether each query ``(px, py)`` (any shape ``Q``) lies strictly within ``tolerance`` of
    one of the points gridded by :func:`points_near_cells` → ``Q`` bool; exactly the test
    against every point, at the cost of the longest cell list."""
    x0, y0, cell, nx, ny = grid
    i = ((px - x0) / cell).floor().clamp(0, nx - 1).long()
    j = ((py - y0) / cell).floor().clamp(0, ny - 1).long()
    near = lists[i * ny + j]  # [*Q, K, 2]
    dx, dy = px[..., None] - near[..., 0], py[..., None] - near[..., 1]
    return (dx * dx + dy * dy).amin(dim=-1) < tolerance**2


def box_targets(
    px: torch.Tensor, py: torch.Tensor, n_sectors: int, radius: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Sector targets ``(vx, vy, τ)``, each ``[1, E]``, for a convex quadrilateral (a box).

    Args:
        px, py: ``[4, E]`` the box's corners in order, in the sensor's frame (sensor centre at
            the origin, angles from its x-axis); worlds last, for contiguous arithmetic.

    The part of the box within ``R`` of the centre is convex; seen from a centre outside the box
    its directions form an interval (narrower than 180°, holding the direction of the box's
    centre) whose ends lie at corners within ``R`` or where edges cross the circle of radius
    ``R``. Expressed as a mid-direction ``v`` and half-width ``γ``, a sector of half-width
    ``h = π/S`` sees the box iff ``v·m_k >= cos(h + γ)``: always when the centre is inside the
    box, never when no point of the box is within ``R``.
    """
    qx, qy = px.roll(-1, dims=0), py.roll(-1, dims=0)  # edge k: corner k to corner k + 1
    dx, dy = qx - px, qy - py
    cx = 0.25 * (px[0] + px[1] + px[2] + px[3])  # [E] the box's centre, summed elementwise
    cy = 0.25 * (py[0] + py[1] + py[2] + py[3])
    # Edge ∩ circle: |p + t(q - p)|² = R², 0 <= t <= 1. Conditions are float masks in {0, 1}
    # (see sosrl.envs.masks: comparisons are slow on the CPU).
    a = dx * dx + dy * dy
    b = px * dx + py * dy
    c = px * px + py * py - radius**2
    disc = b * b - a * c
    root = torch.sqrt(disc.clamp_min(0.0))
    xs, ys, oks = [px], [py], [at_least_zero(-c)]  # corners within R
    for t in ((-b - root) / a, (-b + root) / a):
        xs.append(px + t * dx)
        ys.append(py + t * dy)
        oks.append(at_least_zero(torch.minimum(torch.minimum(disc, t), 1.0 - t)))
    x, y, valid = torch.cat(xs), torch.cat(ys), torch.cat(oks)  # [12, E]
    # Angles relative to the direction of the box's centre: no wrap-around for a convex box.
    norm = torch.sqrt(cx * cx + cy * cy).clamp_min(1e-12)
    ux, uy = cx / norm, cy / norm
    rel = atan2(ux * y - uy * x, ux * x + uy * y)  # in [-π, π]
    # Invalid points are pushed out of [-π, π] (by 8) so that they never set an end.
    lo = torch.addcmul(rel, valid - 1.0, rel.new_tensor(-8.0)).amin(dim=0)
    hi = torch.addcmul(rel, valid - 1.0, rel.new_tensor(8.0)).amax(dim=0)
    seen = valid.amax(dim=0)
    mid = atan2(uy, ux) + 0.5 * (lo + hi)
    tau = torch.cos(math.pi / n_sectors + 0.5 * (hi - lo))
    # The centre inside the box: the cross products of every edge with the corner → centre
    # vector share one sign.
    cross = dy * px - dx * py  # [4, E]
    inside = torch.maximum(at_least_zero(cross.amin(dim=0)), at_least_zero(-cross.amax(dim=0)))
    tau = blend(inside, -2.0, blend(seen, tau, tau.new_tensor(2.0)))
    # Where the box is neither seen nor around the centre, mid is finite and τ = 2 is above
    # every score, so no sector sees it.
    return torch.cos(mid)[None], torch.sin(mid)[None], tau[None]
