"""Named box-pushing layouts (SPEC §2, "Layouts"): where the box starts, the obstacles, the goal,
the walls.

``env.layout`` names one; its values fill the layout keys (``box_start``, ``obstacles``,
``goal``, ``goal_line_x``, ``walls``, ``wall_points``) that a config leaves out, so a layout can
still be adjusted key by key (``env.layout=gap env.goal_line_x=540``). Every layout is
solvable: :data:`ROUTES` holds, per layout, a sequence of team moves that brings the box to the
goal line without contact, which a test plays.

- ``default``: the paper's layout as sosrl reads it — the box upright at the left, a small disc
  in the middle of the way.
- ``two_obstacles``: two larger discs, one above and one below the way, 130 px apart.
- ``gap``: two large discs leave a gap of 150 px, narrower than the box is long (225) and wider
  than it is wide (90): the box must be turned flat to pass.
- ``rotated``: the default obstacle, the box starting at 40°.
- ``authors``: the authors' implementation (SPEC §2, its column): the box upright at (120, 240),
  a disc of radius 15 at (270, 240) on the straight way, the goal point (450, 240) and its line
  15 px beyond, and walls of 160 sampled points (:func:`authors_wall_points`) — a left wall, top
  and bottom walls that converge into a funnel, and a corridor open at its far end.
- ``authors_wide``: the same, in the authors' older, wider walls (:func:`authors_wide_wall_points`):
  top and bottom walls at y = 24 and 456 up to x = 300, a funnel sloping to y = 84 and 396 at
  x = 450, a corridor 312 px wide beyond it and the left wall at x = 20. Their 225 × 90 box fits
  it upright, where the funnel of ``authors`` (a corridor 240 px wide) leaves it no room to turn.
"""

from __future__ import annotations

from typing import Any

EDGES: dict[str, Any] = {"walls": "edges", "wall_points": ()}
"""The layout keys of walls at the world's edges (every layout but ``authors``)."""


def _wall_pixels() -> list[tuple[int, int]]:
    """The authors' walls as whole pixels, in their order (SPEC §2, authors' column): each
    pixel of the 601 × 481 frame belongs to the first of seven walls it lies on, and the walls'
    pixels follow one another, each wall's by increasing x (the left wall's by increasing y).

    Coordinates are the authors' own (their screen's y points down); sosrl takes them as they
    are in its y-up world, a mirror image that the layout's symmetry about y = 240 makes the
    same task (every rule reads the same in either frame).
    """
    top = [(x, 24) for x in range(20, 301)]
    bottom = [(x, 456) for x in range(20, 301)]
    left = [(20, y) for y in range(25, 456)]
    # The funnel: y = 16x/25 - 168 and y = -16x/25 + 648, truncated to whole pixels (floor
    # of the exact fraction; the authors' float arithmetic gives the same for every x).
    upper = [(x, (16 * x - 168 * 25) // 25) for x in range(301, 451)]
    lower = [(x, (-16 * x + 648 * 25) // 25) for x in range(301, 451)]
    corridor_top = [(x, 120) for x in range(451, 601)]
    corridor_bottom = [(x, 360) for x in range(451, 601)]
    return top + bottom + left + upper + lower + corridor_top + corridor_bottom


def authors_wall_points() -> tuple[tuple[float, float], ...]:
    """The 160 wall points of the authors' layout: every 10th pixel of :func:`_wall_pixels`,
    counted across the walls' seams, so that each wall's samples start at another offset."""
    return tuple((float(x), float(y)) for x, y in _wall_pixels()[::10])


def _wide_wall_columns() -> list[list[tuple[int, int]]]:
    """The seven walls of the authors' older, wider layout as whole pixels of the 600 × 480
    frame (x = 0..599, y = 0..479), column by column: entry x lists ``(wall, y)`` of the pixels
    of column x that lie on a wall, by increasing y, each pixel on the first wall whose line
    holds it (SPEC §2, authors' column, "wide walls").

    The walls, in the authors' order: top (y = 24, x ≤ 300), upper funnel (y = 0.4x − 96,
    300 ≤ x < 450), upper corridor (y = 84, x ≥ 450), bottom (y = 456, x ≤ 300), lower funnel
    (y = −0.4x + 576), lower corridor (y = 396, x ≥ 450) and left (x = 20). A pixel lies on a
    funnel line when its y equals the line's float value exactly, the slope computed as the
    authors' floats are (0.5 · 480 / 600): only every 5th column has such a pixel.
    """
    slope = 0.5 * 480 / 600
    columns = []
    for x in range(600):
        on: dict[int, int] = {}  # y -> the first wall holding (x, y)
        for wall, y in enumerate(
            (
                24 if x <= 300 else None,
                slope * x - 96 if 300 <= x < 450 else None,
                84 if x >= 450 else None,
                456 if x <= 300 else None,
                -slope * x + 576 if 300 <= x < 450 else None,
                396 if x >= 450 else None,
            )
        ):
            if y is not None and float(y).is_integer() and 0 <= y < 480:
                on.setdefault(int(y), wall)
        if x == 20:
            for y in range(480):
                on.setdefault(y, 6)
        columns.append([(on[y], y) for y in sorted(on)])
    return columns


def authors_wide_wall_points() -> tuple[tuple[float, float], ...]:
    """The wall points of the wide layout, as the authors' older background builds them: after
    each column x of the frame it appends all seven walls' pixels found so far (each wall's in
    turn, again every column) to one list, and keeps every 10th entry of that list at the end.
    The list repeats points; the distinct ones, in order of first appearance, are the layout's
    868 points."""
    walls: list[list[tuple[int, int]]] = [[] for _ in range(7)]
    kept: list[tuple[int, int]] = []
    position = 0  # the length of the authors' list so far
    for x, column in enumerate(_wide_wall_columns()):
        for wall, y in column:
            walls[wall].append((x, y))
        block = [p for wall in walls for p in wall]
        kept.extend(block[-position % 10 :: 10])  # its entries at positions ≡ 0 (mod 10)
        position += len(block)
    return tuple((float(x), float(y)) for x, y in dict.fromkeys(kept))


LAYOUTS: dict[str, dict[str, Any]] = {
    "default": {
        "box_start": (130.0, 240.0, 90.0),
        "obstacles": ((330.0, 240.0, 10.0),),
        "goal": (520.0, 240.0),
        "goal_line_x": 520.0,
        **EDGES,
    },
    "two_obstacles": {
        "box_start": (130.0, 240.0, 90.0),
        "obstacles": ((300.0, 150.0, 25.0), (420.0, 330.0, 25.0)),
        "goal": (520.0, 240.0),
        "goal_line_x": 520.0,
        **EDGES,
    },
    "gap": {
        "box_start": (130.0, 240.0, 90.0),
        "obstacles": ((330.0, 75.0, 90.0), (330.0, 405.0, 90.0)),
        "goal": (520.0, 240.0),
        "goal_line_x": 520.0,
        **EDGES,
    },
    "rotated": {
        "box_start": (160.0, 240.0, 40.0),
        "obstacles": ((330.0, 240.0, 10.0),),
        "goal": (520.0, 240.0),
        "goal_line_x": 520.0,
        **EDGES,
    },
    "authors": {
        "box_start": (120.0, 240.0, 90.0),
        "obstacles": ((270.0, 240.0, 15.0),),
        "goal": (450.0, 240.0),
        "goal_line_x": 465.0,
        "walls": "points",
        "wall_points": authors_wall_points(),
    },
    "authors_wide": {
        "box_start": (120.0, 240.0, 90.0),
        "obstacles": ((270.0, 240.0, 15.0),),
        "goal": (450.0, 240.0),
        "goal_line_x": 465.0,
        "walls": "points",
        "wall_points": authors_wide_wall_points(),
    },
}
"""Each layout's values of the layout keys."""

# Team moves of two agents (SPEC §2 push table): actions 1 and 4 turn the box -10° in place;
# 3 and 4 push it 10 px along +y of the box frame; 0 and 1 along -y; 5 and 5 push 10 px along +x.
TURN, SIDE_PLUS, SIDE_MINUS, AHEAD = (1, 4), (3, 4), (0, 1), (5, 5)
ROUTES: dict[str, list[tuple[int, int]]] = {
    # Upright (90°) to flat (0°), 60 px aside past the disc, then straight to the goal line.
    "default": [TURN] * 9 + [SIDE_PLUS] * 6 + [AHEAD] * 40,
    "two_obstacles": [TURN] * 9 + [AHEAD] * 40,
    "gap": [TURN] * 9 + [AHEAD] * 40,
    "rotated": [TURN] * 4 + [SIDE_PLUS] * 6 + [AHEAD] * 40,
    # The authors' box (150 x 60): flat, 60 px aside (clear of the disc by 15 px), then 28
    # steps to put its front past 465. (The paper's 225 x 90 box, turning, sweeps a disc of
    # radius 121 px, which the funnel leaves no room for without touching a wall.)
    "authors": [TURN] * 9 + [SIDE_PLUS] * 6 + [AHEAD] * 28,
    # Their 225 x 90 box in the wide walls: upright 70 px along its length, 30 px ahead, where
    # the 121 px its corners sweep clears the left wall, the top wall and the disc; flat, then
    # 21 steps past the disc (its lower side 10 px above it) to put its front past 465.
    "authors_wide": [AHEAD] * 7 + [SIDE_MINUS] * 3 + [TURN] * 9 + [AHEAD] * 21,
}
"""Per layout, the moves of a team of two that solve it (played by a test)."""


def with_layout(env_data: dict[str, Any] | None) -> dict[str, Any] | None:
    """``env_data`` (a config's ``env`` section) with its layout's values for the layout keys it
    leaves out; unchanged without a known ``layout`` (an unknown one is refused by the schema)."""
    if not isinstance(env_data, dict):
        return env_data
    name = env_data.get("layout", "default")
    if not isinstance(name, str) or name not in LAYOUTS:
        return env_data
    return {**LAYOUTS[name], **env_data}


def without_layout(env_data: dict[str, Any]) -> dict[str, Any]:
    """Plain ``env`` data (as saved beside a run) without the layout keys whose values are its
    layout's: reading it back gives the same config, and an override of ``env.layout`` then
    moves them all (the inverse of :func:`with_layout`)."""
    layout = LAYOUTS.get(env_data.get("layout", "default"), {})
    return {k: v for k, v in env_data.items() if k not in layout or v != _plain(layout[k])}


def _plain(value: Any) -> Any:
    return [_plain(v) for v in value] if isinstance(value, tuple) else value
