"""``sosrl play``: a trained team's episodes as GIF or MP4, one frame per step."""

import itertools

import numpy as np
import pytest
from helpers import EASY_LAYOUT
from PIL import Image, ImageSequence

from sosrl.cli import main
from sosrl.experiment import load_config
from sosrl.rundir.read import read_run
from sosrl.viewing.recording import record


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


def test_the_window_runs_headless_and_follows_its_keys(trained, monkeypatch):
    import pygame

    from sosrl.viewing.window import play_window

    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    cfg, networks, _ = read_run(trained)
    recording = record(cfg, networks, 0, cfg.n_agents, 2)
    steps = len(recording.episodes[0])
    script = {3: [pygame.K_SPACE], 5: [pygame.K_RIGHT], 6: [pygame.K_s], 8: [pygame.K_r]}
    script |= {9: [pygame.K_SPACE], 10: [pygame.K_n], 12: [pygame.K_q]}

    def press(frame: int) -> None:
        for key in script.get(frame, []):
            pygame.event.post(pygame.event.Event(pygame.KEYDOWN, key=key))

    shown = play_window(recording, fps=1000, frames=40, before=press)
    assert len(shown) == 12  # q before frame 12
    assert [s.step for s in shown[:3]] == [0, 1, 2]
    assert shown[3].paused and shown[3].step == shown[4].step == 3  # paused: it holds
    assert shown[5].step == 4  # → while paused: one step
    assert not shown[6].sectors and shown[6].step == 4
    assert shown[8].step == 0 and shown[8].paused  # r: the episode again
    assert not shown[9].paused and shown[9].step == 0
    assert shown[10].episode == 1 and shown[10].step == 0  # n: the next episode
    assert shown[11].step == 1 and steps >= 2


def test_without_a_display_or_out_the_episodes_go_into_the_run_directory(trained, tmp_path):
    import shutil

    run = shutil.copytree(trained, tmp_path / "r")
    assert main(["play", str(run)]) == 0
    assert (run / "play.gif").read_bytes().startswith(b"GIF8")
    assert main(["play", str(run)]) == 2  # it exists: --force replaces it


def test_the_best_runs_greedy_episode_goes_to_tensorboard_as_a_video(tmp_path, monkeypatch):
    import sosrl.rundir.outputs as outputs
    from sosrl.trainers import train
    from sosrl.viewing import video as tb_video

    cfg = load_config("box_pushing", [*EASY_LAYOUT, "train.runs=2", "train.episodes=4"])
    result = train(cfg)
    best = int((100.0 * result.greedy.success.float()).argmax())  # the trajectory's run
    assert outputs.best_run(result, cfg) == best
    video = tb_video.greedy_video(cfg, result.networks, best)
    assert video.dtype == np.uint8 and video.shape[0] == 1 and video.shape[2:] == (3, 240, 300)
    assert video.shape[1] == int(result.greedy.length[best]) + 1  # the start and every step

    class Logger:
        def __init__(self):
            self.calls = {}

        def __getattr__(self, name):
            return lambda *args, **kwargs: self.calls.setdefault(name, (args, kwargs))

    for installed in (False, True):
        monkeypatch.setattr(tb_video, "video_writer_installed", lambda i=installed: i)
        logger, run_dir = Logger(), tmp_path / f"run{installed}"
        run_dir.mkdir()
        outputs.write_outputs(result, cfg, run_dir, logger)
        assert ("add_video" in logger.calls) == installed
    (tag, frames), kwargs = logger.calls["add_video"]
    assert tag == "greedy/episode" and np.array_equal(frames, video) and kwargs["fps"] == 10


def tensorboard_videos(log_dir) -> dict[str, list[tuple[int, bytes, int, int]]]:
    """Each image tag of a TensorBoard log: ``(step, encoded bytes, width, height)``."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(log_dir), size_guidance={"images": 0})
    events.Reload()
    return {
        tag: [(e.step, e.encoded_image_string, e.width, e.height) for e in events.Images(tag)]
        for tag in events.Tags()["images"]
    }


@pytest.mark.slow  # trainings of several cells, 10-30 s
def test_eval_video_films_every_evaluation_hook_into_tensorboard_without_changing_training(
    tmp_path,
):
    pytest.importorskip("moviepy", reason="the video extra (in dev) writes TensorBoard videos")
    argv = ["train", *EASY_LAYOUT, "train.runs=2", "train.episodes=6", f"train.out_dir={tmp_path}"]
    filmed = [*argv, "train.eval_every=2", "train.eval_video=true", "train.name=filmed"]
    assert main([*filmed, "--no-progress"]) == 0
    assert main([*argv, "train.eval_every=2", "train.name=plain", "--no-progress"]) == 0
    videos = tensorboard_videos(tmp_path / "filmed" / "tb")
    hooks = videos["eval/greedy_episode"]
    # Episodes 2 and 4 during training, and the final networks at the end (episode 6).
    assert len(hooks) == 3 and sorted({step for step, *_ in hooks}) == [s for s, *_ in hooks]
    (end,) = videos["greedy/episode"]
    for _, data, width, height in [*hooks, end]:
        assert data.startswith(b"GIF8") and (width, height) == (300, 240)  # half the world
    assert "eval/greedy_episode" not in tensorboard_videos(tmp_path / "plain" / "tb")
    # Filming plays in worlds of its own: the trained networks are byte for byte the same.
    for name in ("networks.pt", "summary.json"):
        assert (tmp_path / "filmed" / name).read_bytes() == (tmp_path / "plain" / name).read_bytes()


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        ([], "train.eval_video: films the evaluation hooks: set train.eval_every too (got True)"),
        (["train.eval_every=2"], 'needs moviepy<2: pip install -e ".[video]"'),
    ],
)
def test_eval_video_without_hooks_or_moviepy_is_refused_before_training(
    tmp_path, capsys, monkeypatch, extra, message
):
    from sosrl.viewing import video

    monkeypatch.setattr(video, "video_writer_installed", lambda: False)
    argv = ["train", *EASY_LAYOUT, "train.eval_video=true", *extra, f"train.out_dir={tmp_path}"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []  # no run directory made
