"""Named box-pushing layouts (SPEC §2, "Layouts"): where the box starts, the obstacles, the goal.

``env.layout`` names one; its values fill the layout keys (``box_start``, ``obstacles``,
``goal``, ``goal_line_x``) that a config leaves out, so a layout can still be adjusted key by key
(``env.layout=gap env.goal_line_x=540``). Every layout is solvable: :data:`ROUTES` holds, per
layout, a sequence of team moves that brings the box to the goal line without contact, which a
test plays.

- ``default``: the paper's layout as sosrl reads it — the box upright at the left, a small disc
  in the middle of the way.
- ``two_obstacles``: two larger discs, one above and one below the way, 130 px apart.
- ``gap``: two large discs leave a gap of 150 px, narrower than the box is long (225) and wider
  than it is wide (90): the box must be turned flat to pass.
- ``rotated``: the default obstacle, the box starting at 40°.
"""

from __future__ import annotations

from typing import Any

LAYOUTS: dict[str, dict[str, Any]] = {
    "default": {
        "box_start": (130.0, 240.0, 90.0),
        "obstacles": ((330.0, 240.0, 10.0),),
        "goal": (520.0, 240.0),
        "goal_line_x": 520.0,
    },
    "two_obstacles": {
        "box_start": (130.0, 240.0, 90.0),
        "obstacles": ((300.0, 150.0, 25.0), (420.0, 330.0, 25.0)),
        "goal": (520.0, 240.0),
        "goal_line_x": 520.0,
    },
    "gap": {
        "box_start": (130.0, 240.0, 90.0),
        "obstacles": ((330.0, 75.0, 90.0), (330.0, 405.0, 90.0)),
        "goal": (520.0, 240.0),
        "goal_line_x": 520.0,
    },
    "rotated": {
        "box_start": (160.0, 240.0, 40.0),
        "obstacles": ((330.0, 240.0, 10.0),),
        "goal": (520.0, 240.0),
        "goal_line_x": 520.0,
    },
}
"""Each layout's values of the layout keys."""

LAYOUT_KEYS = ("box_start", "obstacles", "goal", "goal_line_x")

# Team moves of two agents (SPEC §2 push table): actions 1 and 4 turn the box -10° in place;
# 3 and 4 push it 10 px along +y of the box frame; 0 and 1 along -y; 5 and 5 push 10 px along +x.
TURN, SIDE_PLUS, SIDE_MINUS, AHEAD = (1, 4), (3, 4), (0, 1), (5, 5)
ROUTES: dict[str, list[tuple[int, int]]] = {
    # Upright (90°) to flat (0°), 60 px aside past the disc, then straight to the goal line.
    "default": [TURN] * 9 + [SIDE_PLUS] * 6 + [AHEAD] * 40,
    "two_obstacles": [TURN] * 9 + [AHEAD] * 40,
    "gap": [TURN] * 9 + [AHEAD] * 40,
    "rotated": [TURN] * 4 + [SIDE_PLUS] * 6 + [AHEAD] * 40,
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
