"""A pygame window that plays a :class:`~sosrl.viewing.recording.Recording` at its pace.

Keys: space pauses and resumes; → steps one frame while paused; n goes to the next episode;
r restarts the episode; s shows or hides the sensor's lit sectors; q or Esc quits. An overlay
shows the step, the step's reward terms, the outcome and each agent's push region. At the end
of an episode the next one follows; the last one's end stays on screen until q.

The window runs headless too (``SDL_VIDEODRIVER=dummy``): ``frames`` bounds the loop and
``before`` can post key events, which is how the tests drive it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sosrl.envs.drawing import pygame_module
from sosrl.viewing.recording import Recording


@dataclass
class Shown:
    """What one frame of the window showed."""

    episode: int
    step: int
    paused: bool
    sectors: bool


KEYS = {
    "space": "pause",
    "right": "step",
    "n": "next",
    "r": "restart",
    "s": "sectors",
    "q": "quit",
    "escape": "quit",
}
"""Each key's command (pygame's key names)."""


def play_window(
    recording: Recording,
    fps: float,
    title: str = "sosrl play",
    frames: int | None = None,
    before: Callable[[int], None] | None = None,
) -> list[Shown]:
    """Show ``recording`` in a window at ``fps`` frames a second until q/Esc, the window is
    closed, or ``frames`` frames have been shown; ``before(i)`` runs before frame ``i`` (a test
    posts its key events there). Returns what every frame showed."""
    pg = pygame_module(display=True)
    pg.display.init()
    pg.font.init()
    try:
        return _loop(pg, recording, fps, title, frames, before)
    finally:
        pg.display.quit()


def _loop(pg, recording, fps, title, frames, before) -> list[Shown]:
    height, width = recording.episodes[0][0].shape[:2]
    screen = pg.display.set_mode((width, height))
    pg.display.set_caption(title)
    font = pg.font.Font(None, 20)
    clock = pg.time.Clock()
    episode, step, paused, sectors = 0, 0, False, True
    shown: list[Shown] = []
    while frames is None or len(shown) < frames:
        if before is not None:
            before(len(shown))
        command = _commands(pg)
        if "quit" in command:
            break
        if "pause" in command:
            paused = not paused
        if "sectors" in command:
            sectors = not sectors
        if "restart" in command:
            step = 0
        if "next" in command:
            episode, step = (episode + 1) % len(recording.episodes), 0
        last = len(recording.episodes[episode]) - 1
        if paused and "step" in command:
            step = min(step + 1, last)
        pictures = recording.episodes if sectors else recording.plain
        _draw(pg, screen, font, pictures[episode][step], recording.notes[episode][step])
        shown.append(Shown(episode, step, paused, sectors))
        clock.tick(fps)
        if not paused:
            if step < last:
                step += 1
            elif episode + 1 < len(recording.episodes):
                episode, step = episode + 1, 0
    return shown


def _commands(pg) -> set[str]:
    """The commands of the keys pressed since the last frame (and quit for a closed window)."""
    out = set()
    for event in pg.event.get():
        if event.type == pg.QUIT:
            out.add("quit")
        elif event.type == pg.KEYDOWN:
            command = KEYS.get(pg.key.name(event.key))
            if command is not None:
                out.add(command)
    return out


def _draw(pg, screen, font, frame: np.ndarray, notes: list[str]) -> None:
    screen.blit(pg.surfarray.make_surface(frame.swapaxes(0, 1)), (0, 0))
    y = 6
    for line in filter(None, notes):
        screen.blit(font.render(line, True, (20, 20, 20), (255, 255, 255)), (8, y))
        y += 18
    pg.display.flip()
