"""What a finished training leaves in its run directory (see :mod:`sosrl.rundir.layout`)."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Any

import numpy as np

from sosrl.envs.drawing import save_png
from sosrl.envs.registry import get_task
from sosrl.envs.step import Outcome
from sosrl.evaluation.recording import record
from sosrl.experiment import resolved
from sosrl.files import write_json
from sosrl.modules.saving import save_networks
from sosrl.rundir.layout import EPISODES, NETWORKS, SUMMARY, TRAJECTORY
from sosrl.trainers.config import ExperimentConfig
from sosrl.trainers.iql import TrainResult


def write_outputs(result: TrainResult, cfg: ExperimentConfig, run_dir: Path, logger=None) -> None:
    """Write the episode log, the final networks, the greedy trajectory picture and, last,
    ``summary.json`` into ``run_dir``; with a TensorBoard ``logger``, the picture, a video of
    the best run's greedy episode (where moviepy is installed) and the hyper-parameters with the
    greedy score too."""
    result.episodes.save(run_dir / EPISODES)
    meta = {"task": cfg.task, "seed": cfg.seed, "env_steps": result.env_steps}
    save_networks(result.networks, run_dir / NETWORKS, meta)
    summary = summary_of(result, cfg)
    frame = trajectory_picture(result, cfg)
    save_png(frame, run_dir / TRAJECTORY)
    if logger is not None:
        logger.add_image("greedy/trajectory", frame, dataformats="HWC")
        if video_writer_installed():  # TensorBoard writes videos through moviepy
            logger.add_video("greedy/episode", greedy_video(result, cfg), fps=VIDEO_FPS)
        flat = {
            k: v
            for k, v in _flatten(resolved(cfg)).items()
            if isinstance(v, (int, float, str, bool))
        }
        logger.add_hparams(flat, {"hparam/greedy_score": summary["greedy"]["score"]}, run_name=".")
        logger.flush()
    write_json(run_dir / SUMMARY, summary)


def summary_of(result: TrainResult, cfg: ExperimentConfig) -> dict[str, Any]:
    """``summary.json``'s content: the greedy test of every run (SPEC §4) and its score, the
    evaluation hooks' results."""
    g = result.greedy
    per_run = get_task(cfg.task).score(g)  # box-pushing: 100 on success; self-assembly: R_goal
    return {
        "task": cfg.task,
        "n_agents": cfg.n_agents,
        "runs": cfg.train.runs,
        "episodes_per_run": cfg.train.episodes,
        "env_steps": result.env_steps,
        "greedy": {
            "score": float(per_run.float().mean()),
            "score_per_run": [round(float(x), 4) for x in per_run],
            "success_percent": float(g.success.float().mean() * 100.0),
            "outcome": g.outcome.tolist(),
            "return": [round(float(x), 4) for x in g.returns],
            "length": g.length.tolist(),
        },
        "evaluations": result.evaluations,
    }


def trajectory_picture(result: TrainResult, cfg: ExperimentConfig):
    """The motion trace ``[H, W, 3]`` of the best greedy episode (a successful one where there
    is one)."""
    task = get_task(cfg.task)
    g = result.greedy
    run = int(task.score(g).argmax())
    steps = int(g.length[run])
    outcome = Outcome(int(g.outcome[run])).name.lower()
    caption = f"greedy, run {run}, N = {cfg.n_agents}: {outcome}, {steps} steps"
    return task.render_trace(cfg.env, g.poses[run, : steps + 1], caption=caption)


VIDEO_FPS = 10
"""Frames a second of the greedy episode's TensorBoard video."""


def video_writer_installed() -> bool:
    """Whether TensorBoard can write a video here (it needs moviepy < 2: the ``video``
    extra); without it the run's TensorBoard log has the trajectory picture only."""
    return importlib.util.find_spec("moviepy") is not None


def greedy_video(result: TrainResult, cfg: ExperimentConfig) -> np.ndarray:
    """A greedy episode of the best run, one frame per step, ``[1, T, 3, H, W]`` (uint8), as
    ``SummaryWriter.add_video`` takes it. Greedy play is deterministic, so this is the
    episode of the run's greedy test."""
    run = int(get_task(cfg.task).score(result.greedy).argmax())
    recording = record(cfg, result.networks, run, cfg.n_agents, 1, scale=0.5)
    return np.stack(recording.episodes[0]).transpose(0, 3, 1, 2)[None]


def _flatten(data: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in data.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        elif isinstance(v, list):
            out[key] = str(v)
        else:
            out[key] = v
    return out
