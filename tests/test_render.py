import math

import numpy as np
import pytest
import torch

from sosrl.envs import BoxPushingConfig, BoxPushingEnv
from sosrl.envs.box_pushing.dynamics import BoxPushingParams
from sosrl.envs.box_pushing.heuristic import HeuristicPolicy
from sosrl.envs.box_pushing.observation import observe
from sosrl.envs.box_pushing.render import render_frame, render_trace
from sosrl.envs.drawing import pygame_module, save_png
from sosrl.experiment import load_config

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def test_frame_shows_the_world():
    env = BoxPushingEnv(3, 4, seed=0)
    env.reset()
    frame = env.render(world=2)
    assert frame.shape == (480, 600, 3) and frame.dtype == np.uint8
    colours = {tuple(c) for c in frame.reshape(-1, 3)[::7]}
    assert len(colours) > 5  # background, walls, box, agents, obstacle, sectors
    # The obstacle disc is drawn at its world position (y flipped for the screen).
    assert tuple(frame[480 - 240, 330]) == (150, 40, 40)
    big = env.render(scale=2.0)
    assert big.shape == (960, 1200, 3)
    with pytest.raises(IndexError):
        env.render(world=3)


def test_lit_sectors_change_the_picture():
    cfg = BoxPushingConfig()
    pose = (130.0, 240.0, 1.5707963)
    dark = render_frame(cfg, pose, [0, 1], [0] * 8)
    lit = render_frame(cfg, pose, [0, 1], [1] * 8)
    assert (dark != lit).any()


def test_png_written_and_readable(tmp_path):
    env = BoxPushingEnv(1, 2, seed=0)
    td = env.rollout(500, HeuristicPolicy(env.config, 2))[0]
    poses = torch.cat((td[:1]["info", "box_pose"], td["next", "info", "box_pose"]))
    trace = render_trace(env.config, poses, td["next", "agents", "region"][-1].tolist(), every=3)
    path = save_png(trace, tmp_path / "sub" / "trace.png")
    data = path.read_bytes()
    assert data.startswith(PNG_SIGNATURE) and len(data) > 1000
    img = pygame_module().image.load(str(path))
    assert img.get_size() == (600, 480)


def test_trace_rejects_bad_input():
    with pytest.raises(ValueError, match="at least one pose"):
        render_trace(BoxPushingConfig(), torch.zeros(0, 3))
    with pytest.raises(ValueError, match="every"):
        render_trace(BoxPushingConfig(), torch.zeros(1, 3), every=0)
    with pytest.raises(ValueError, match="uint8"):
        save_png(np.zeros((4, 4), dtype=np.uint8), "x.png")


@pytest.mark.slow  # a fresh interpreter importing pygame and moviepy: seconds
def test_drawing_and_then_writing_a_tensorboard_video_brings_up_no_sound_device():
    # TensorBoard's add_video imports moviepy, which initialises all of pygame: its audio
    # must not probe the machine's sound card (a screen of ALSA errors where there is none).
    import os
    import subprocess
    import sys

    pytest.importorskip("moviepy")
    script = (
        "from sosrl.envs.drawing import pygame_module; pygame_module();"
        "import numpy as np; from torch.utils.tensorboard import summary;"
        "summary.make_video(np.zeros((2, 8, 8, 3), dtype=np.uint8), 10);"
        "import pygame; print(pygame.mixer.get_init() is not None)"
    )
    env = {k: v for k, v in os.environ.items() if k != "SDL_AUDIODRIVER"}
    env["PYTHONPATH"] = os.pathsep.join(sys.path)
    done = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert "ALSA" not in done.stderr and "audio" not in done.stderr.lower(), done.stderr
    assert done.stdout.strip() == "True"  # pygame's mixer came up, on the silent driver


@pytest.mark.parametrize("heading", [-90.0, 0.0])
def test_the_lit_sectors_drawn_are_those_observe_sees_from_the_sensor_axis(heading):
    # The authors' box upright at the start, turned 20° so that no sector boundary lies on an
    # axis: the sectors measure from the box's x-axis turned by sensor_heading (SPEC §2).
    cfg = load_config("box_pushing_authors", [f"env.sensor_heading={heading}"]).env
    pose = (150.0, 240.0, math.radians(110.0))
    params = BoxPushingParams.from_config(cfg, "cpu", torch.float64)
    bits = observe(params, torch.tensor([pose], dtype=torch.float64), cfg.sensor_range, False)
    bits = bits[0, :8].tolist()
    assert 0 < sum(bits) < 8  # some sectors see a wall or the disc, some do not
    frame = render_frame(cfg, pose, sensor_bits=bits).astype(int)
    axis = pose[2] + math.radians(heading)
    for k, on in enumerate(bits):
        # A pixel deep inside sector k, past the box's corners (80 px) and the agents.
        phi = axis + (k + 0.5) * math.pi / 4
        px = round(pose[0] + 130 * math.cos(phi))
        py = round(cfg.world_size[1] - (pose[1] + 130 * math.sin(phi)))
        r, g, b = frame[py, px]
        assert (r - b > 60) == bool(on), (k, on, (r, g, b))  # lit sectors are drawn amber
