"""What a finished training leaves in its run directory (see :mod:`sosrl.rundir.layout`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from sosrl.envs.drawing import save_png
from sosrl.envs.registry import get_task
from sosrl.envs.step import Outcome
from sosrl.experiment import ExperimentConfig, resolved
from sosrl.files import write_json
from sosrl.modules.saving import save_networks
from sosrl.rundir.layout import EPISODES, NETWORKS, SUMMARY, TRAJECTORY
from sosrl.trainers.loop import TrainResult
from sosrl.viewing import video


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
        if video.video_writer_installed():  # TensorBoard writes videos through moviepy
            clip = video.greedy_video(cfg, result.networks, best_run(result, cfg))
            logger.add_video("greedy/episode", clip, fps=video.VIDEO_FPS)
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
        "env_steps_per_run": cfg.train.env_steps,
        "env_steps": result.env_steps,
        "episodes_done": result.episodes.count.clamp(max=cfg.train.episodes).tolist(),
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


def best_run(result: TrainResult, cfg: ExperimentConfig) -> int:
    """The run of the highest greedy score (the first of equals): the one drawn and filmed."""
    return int(get_task(cfg.task).score(result.greedy).argmax())


def trajectory_picture(result: TrainResult, cfg: ExperimentConfig):
    """The motion trace ``[H, W, 3]`` of the best greedy episode (a successful one where there
    is one)."""
    task = get_task(cfg.task)
    g = result.greedy
    run = best_run(result, cfg)
    steps = int(g.length[run])
    outcome = Outcome(int(g.outcome[run])).name.lower()
    caption = f"greedy, run {run}, N = {cfg.n_agents}: {outcome}, {steps} steps"
    return task.render_trace(cfg.env, g.poses[run, : steps + 1], caption=caption)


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
