"""``sosrl render``: a picture of one episode (motion trace) or of the start state (frame)."""

from __future__ import annotations

import argparse
import math

import torch
from torchrl.envs.utils import RandomPolicy

from sosrl.cli.common import add_config_arguments, config_from_args, output_path
from sosrl.config import ConfigError
from sosrl.envs.box_pushing.heuristic import HeuristicPolicy
from sosrl.envs.drawing import save_png
from sosrl.envs.registry import get_task, make_env
from sosrl.envs.step import Outcome
from sosrl.experiment import episode_env


def add_parser(sub: argparse._SubParsersAction, name: str) -> None:
    p = sub.add_parser(
        name,
        help="draw an episode's motion trace (or the start frame) as PNG",
        description="Run one episode in one world and draw the box's motion trace, or draw the "
        "start state with --frame.",
    )
    add_config_arguments(p)
    p.add_argument("--out", required=True, help="PNG file to write")
    p.add_argument("--force", action="store_true", help="replace --out if it exists")
    p.add_argument(
        "--policy",
        choices=("heuristic", "random"),
        default=None,
        help="who acts: box-pushing's scripted team (the default there; needs n_agents >= 2) "
        "or uniform random actions (the default for self-assembly)",
    )
    p.add_argument("--frame", action="store_true", help="draw the start frame, not an episode")
    p.add_argument("--scale", type=float, default=1.0, help="screen px per world px")
    p.add_argument("--every", type=int, default=1, help="outline every k-th pose of the trace")


def run(args: argparse.Namespace) -> int:
    cfg = config_from_args(args.config)
    out = output_path(args.out, "--out", ".png", args.force)
    if not (args.scale > 0 and math.isfinite(args.scale)):
        raise ConfigError("--scale", args.scale, "must be a positive number")
    if args.every < 1:
        raise ConfigError("--every", args.every, "must be an integer >= 1")
    policy_name = args.policy or ("heuristic" if cfg.task == "box_pushing" else "random")
    if policy_name == "heuristic" and cfg.task != "box_pushing":
        raise ConfigError("--policy", "heuristic", "the scripted team exists for box_pushing only")
    if policy_name == "heuristic" and cfg.n_agents < 2:
        raise ConfigError("n_agents", cfg.n_agents, "the heuristic policy needs at least 2")
    env = make_env(cfg.task, 1, cfg.n_agents, episode_env(cfg), seed=cfg.seed)
    td = env.reset()
    if args.frame:
        save_png(env.render(scale=args.scale, caption=f"{cfg.task}, N = {cfg.n_agents}"), out)
        print(f"start frame of {cfg.task} (N = {cfg.n_agents}) -> {out}")
        return 0
    torch.manual_seed(cfg.seed)  # RandomPolicy draws from the global generator
    if policy_name == "heuristic":
        policy = HeuristicPolicy(cfg.env, cfg.n_agents)
    else:
        policy = RandomPolicy(env.action_spec)
    limit = episode_env(cfg).max_steps  # train.step_unit: agent decisions or env steps
    steps = env.rollout(limit, policy, tensordict=td, auto_reset=False)[0]
    poses = torch.cat(
        (steps[:1].get(("info", "box_pose")), steps.get(("next", "info", "box_pose")))
    )
    outcome = Outcome(int(steps.get(("next", "info", "outcome"))[-1]))
    ret = float(steps.get(("next", "agents", "reward"))[:, 0].sum())
    caption = f"{policy_name}, N = {cfg.n_agents}: {outcome.name.lower()} after {len(steps)} steps"
    regions = steps.get(("next", "agents", "region"))[-1].tolist()
    trace = get_task(cfg.task).render_trace
    save_png(trace(cfg.env, poses, regions, args.every, args.scale, caption), out)
    print(f"{cfg.task}, {caption}, return {ret:.1f} -> {out}")
    return 0
