"""The run directory of a training: what is written, atomically, and how networks load back.

Layout (``<out_dir>/<name>/``):

* ``config.yaml`` — the resolved config, written before training starts;
* ``episodes.npz`` — per-run, per-episode return, reward terms, length, outcome;
* ``networks.pt`` — every run's final networks (plain tensors, loads with ``weights_only``);
* ``summary.json`` — the greedy test of every run (outcome, return, length) and the score,
  the evaluation hooks' results (if any ran);
* ``trajectory.png`` — motion trace of a greedy episode (a successful one where there is one);
* ``tb/`` — TensorBoard logs.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch

from sosrl.config import ConfigError, dump_yaml
from sosrl.experiment import ExperimentConfig, resolved
from sosrl.modules.dueling import BatchedDuelingQNet

if TYPE_CHECKING:
    from sosrl.trainers.iql import TrainResult

NETWORKS_FORMAT = "sosrl.networks/1"


def create_run_dir(cfg: ExperimentConfig, name: str) -> Path:
    """Make the run directory and write ``config.yaml``; refuse one that already has files."""
    run_dir = Path(cfg.train.out_dir) / name
    if run_dir.exists() and any(run_dir.iterdir()):
        raise ConfigError("train.name", name, f"run directory {run_dir} exists and is not empty")
    run_dir.mkdir(parents=True, exist_ok=True)
    # The directory is claimed by config.yaml appearing, whole, under a name that must not exist
    # yet: of two trainings started into one directory at once, one fails here.
    target = run_dir / "config.yaml"
    tmp = run_dir / f".config.yaml.{os.getpid()}.tmp"
    text = dump_yaml(resolved(cfg))
    tmp.write_text(text)
    try:
        try:
            os.link(tmp, target)  # atomic, and refuses an existing target
        except FileExistsError:
            raise
        except OSError:  # a file system without hard links: an exclusive create instead
            with open(target, "x") as f:
                f.write(text)
    except FileExistsError:
        busy = f"run directory {run_dir} is being used by another training"
        raise ConfigError("train.name", name, busy) from None
    finally:
        tmp.unlink()
    return run_dir


def write_config(cfg: ExperimentConfig, run_dir: Path) -> None:
    """``config.yaml``: the resolved config, written before training starts."""
    atomic_write_text(run_dir / "config.yaml", dump_yaml(resolved(cfg)))


def atomic_write_text(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def save_networks(net: BatchedDuelingQNet, path: Path, meta: dict[str, Any]) -> Path:
    """Write networks as plain tensors and numbers (safe to load with ``weights_only=True``)."""
    payload = {
        "format": NETWORKS_FORMAT,
        "runs": net.n_runs,
        "agents": net.n_agents,
        "in_features": net.in_features,
        "hidden": list(net.hidden),
        "n_actions": net.n_actions,
        "weights": [w.detach().cpu().clone() for w in net.weights],
        "biases": [b.detach().cpu().clone() for b in net.biases],
        "meta": meta,
    }
    tmp = path.with_name(path.name + ".tmp")
    torch.save(payload, tmp)
    os.replace(tmp, path)
    return path


def load_networks(path: str | Path, device: str = "cpu") -> BatchedDuelingQNet:
    """Load ``networks.pt`` back into a :class:`BatchedDuelingQNet` (never unpickles code)."""
    path = Path(path)
    try:
        payload = torch.load(path, map_location=device, weights_only=True)
    except Exception as err:  # a truncated, foreign or hostile file
        raise ValueError(f"{path}: not a sosrl networks file ({type(err).__name__})") from None
    if not isinstance(payload, dict) or payload.get("format") != NETWORKS_FORMAT:
        raise ValueError(f"{path}: not a sosrl networks file (format {NETWORKS_FORMAT} expected)")
    net = BatchedDuelingQNet(
        payload["runs"],
        payload["agents"],
        payload["in_features"],
        payload["hidden"],
        payload["n_actions"],
        device=device,
    )
    with torch.no_grad():
        for dst, src in zip(
            [*net.weights, *net.biases], [*payload["weights"], *payload["biases"]], strict=True
        ):
            if dst.shape != src.shape:
                raise ValueError(
                    f"{path}: tensor of shape {tuple(src.shape)} where "
                    f"{tuple(dst.shape)} was expected"
                )
            dst.copy_(src)
    return net


def write_outputs(result: TrainResult, cfg: ExperimentConfig, logger=None) -> None:
    """Write everything a finished training leaves behind into ``result.run_dir``."""
    run_dir = result.run_dir
    assert run_dir is not None
    result.episodes.save(run_dir / "episodes.npz")
    save_networks(
        result.networks,
        run_dir / "networks.pt",
        {"task": cfg.task, "seed": cfg.seed, "env_steps": result.env_steps},
    )
    from sosrl.envs.registry import get_task

    g = result.greedy
    per_run = get_task(cfg.task).score(g)  # box-pushing: 100 on success; self-assembly: R_goal
    score = float(per_run.float().mean())
    summary = {
        "task": cfg.task,
        "n_agents": cfg.n_agents,
        "runs": cfg.train.runs,
        "episodes_per_run": cfg.train.episodes,
        "env_steps": result.env_steps,
        "greedy": {
            "score": score,
            "score_per_run": [round(float(x), 4) for x in per_run],
            "success_percent": float(g.success.float().mean() * 100.0),
            "outcome": g.outcome.tolist(),
            "return": [round(float(x), 4) for x in g.returns],
            "length": g.length.tolist(),
        },
        "evaluations": result.evaluations,
    }
    atomic_write_text(run_dir / "summary.json", json.dumps(summary, indent=2) + "\n")
    frame = _trajectory(result, cfg)
    if frame is not None:
        from sosrl.envs.drawing import save_png

        save_png(frame, run_dir / "trajectory.png")
    if logger is not None:
        if frame is not None:
            logger.add_image("greedy/trajectory", frame, dataformats="HWC")
        flat = {
            k: v
            for k, v in _flatten(resolved(cfg)).items()
            if isinstance(v, (int, float, str, bool))
        }
        logger.add_hparams(flat, {"hparam/greedy_score": score}, run_name=".")
        logger.flush()


def _trajectory(result: TrainResult, cfg: ExperimentConfig):
    from sosrl.envs.registry import get_task

    task = get_task(cfg.task)
    g = result.greedy
    scores = task.score(g)
    run = int(scores.argmax())  # the best greedy episode: a successful one where there is one
    steps = int(g.length[run])
    caption = f"greedy, run {run}, N = {cfg.n_agents}: {_name(int(g.outcome[run]))}, {steps} steps"
    return task.render_trace(cfg.env, g.poses[run, : steps + 1], caption=caption)


def _name(code: int) -> str:
    from sosrl.envs.outcome import Outcome

    return Outcome(code).name.lower()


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
