"""``sosrl play``: a trained team's episodes as GIF or MP4, one frame per step."""

import itertools

import numpy as np
import pytest
from helpers import EASY_LAYOUT
from PIL import Image, ImageSequence

from sosrl.cli import main
from sosrl.evaluation.recording import record
from sosrl.experiment import load_config
from sosrl.rundir.read import read_run


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs")
    argv = ["train", *EASY_LAYOUT, "train.runs=2", "train.episodes=6", f"train.out_dir={out}"]
    assert main([*argv, "train.name=r", "--no-progress"]) == 0
    return out / "r"


def gif_frames(path) -> list[np.ndarray]:
    with Image.open(path) as image:
        return [np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(image)]


def test_a_gif_has_a_frame_per_step_of_the_rendered_size(trained, tmp_path, capsys):
    out = tmp_path / "team.gif"
    assert main(["play", str(trained), "--run", "1", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    cfg, networks, _ = read_run(trained)
    episode = record(cfg, networks, 1, cfg.n_agents, 1)
    steps = episode.lengths[0]
    assert f"after {steps} steps" in printed
    frames = gif_frames(out)
    assert len(frames) == steps + 1  # the start and every step
    assert frames[0].shape == episode.frames[0].shape == (480, 600, 3)
    assert all(not np.array_equal(a, b) for a, b in itertools.pairwise(frames))


def test_a_bigger_noisy_team_plays_several_episodes_into_an_mp4(trained, tmp_path):
    iio = pytest.importorskip("imageio.v3")
    pytest.importorskip("imageio_ffmpeg")
    out = tmp_path / "team.mp4"
    argv = ["play", str(trained), "--team-size", "3", "--noise", "0.2", "--episodes", "2"]
    assert main([*argv, "--out", str(out), "--seed", "4"]) == 0
    cfg, _, _ = read_run(trained)
    frames = iio.imread(out)
    assert frames.shape[1:] == (480, 608, 3)  # padded to whole 16-px blocks
    assert 2 <= len(frames) <= 2 * (cfg.env.max_steps + 1)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["{missing}"], "RUN_DIR"),
        (["{run}", "--run", "2"], "--run: the run directory has runs 0 to 1"),
        (["{run}", "--run", "-1"], "--run"),
        (["{run}", "--team-size", "0"], "--team-size: must be an integer >= 1"),
        (["{run}", "--team-size", "500"], "--team-size: this layout holds at most"),
        (["{run}", "--noise", "1.5"], "--noise"),
        (["{run}", "--episodes", "0"], "--episodes"),
        (["{run}", "--fps", "0"], "--fps"),
    ],
)
def test_bad_input_is_one_line_and_writes_nothing(trained, tmp_path, capsys, argv, message):
    out = tmp_path / "team.gif"
    words = [a.format(run=trained, missing=tmp_path / "missing") for a in argv]
    assert main(["play", *words, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not out.exists()


def test_an_unwritable_or_existing_out_is_refused_before_playing(trained, tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("precious")
    for out, message in (
        (blocker / "team.gif", "--out: lies in"),
        (tmp_path / "team.png", "--out: must end in .gif or .mp4"),
        (trained / "trajectory.png", "--out: must end in .gif or .mp4"),
    ):
        assert main(["play", str(trained), "--out", str(out)]) == 2
        assert message in capsys.readouterr().err
    taken = tmp_path / "taken.gif"
    taken.write_bytes(b"kept")
    assert main(["play", str(trained), "--out", str(taken)]) == 2
    assert "exists; add --force" in capsys.readouterr().err
    assert taken.read_bytes() == b"kept" and blocker.read_text() == "precious"
    assert main(["play", str(trained), "--out", str(taken), "--force"]) == 0
    assert taken.read_bytes().startswith(b"GIF8")
    assert load_config(str(trained / "config.yaml")).n_agents == 2
