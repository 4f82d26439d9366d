"""SelfAssemblyEnv: specs, both back-ends, and their agreement (SPEC §3)."""

import pytest
import torch
from torchrl.envs.utils import RandomPolicy, check_env_specs

from sosrl.envs.self_assembly import SelfAssemblyConfig, SelfAssemblyEnv


@pytest.mark.parametrize("backend", ["torch", "pymunk"])
@pytest.mark.parametrize(("num_envs", "n_agents"), [(1, 1), (6, 4), (3, 12)])
def test_check_env_specs(backend, num_envs, n_agents):
    env = SelfAssemblyEnv(num_envs, n_agents, backend=backend, seed=0)
    check_env_specs(env)
    assert env.observation_spec["agents", "observation"].shape == (num_envs, n_agents, 29)


def drive(a, b, steps, seed=0):
    """Step both envs with the same random actions (auto-reset); yield both outputs."""
    g = torch.Generator().manual_seed(seed)
    ta, tb = a.reset(), b.reset()
    for _ in range(steps):
        act = torch.randint(6, (a.num_envs, a.n_agents), generator=g)
        ta.set(("agents", "action"), act)
        tb.set(("agents", "action"), act.clone())
        oa, ta = a.step_and_maybe_reset(ta)
        ob, tb = b.step_and_maybe_reset(tb)
        yield oa["next"], ob["next"]


def test_backends_agree_in_float64():
    a = SelfAssemblyEnv(250, 4, backend="torch", dtype=torch.float64, seed=0)
    b = SelfAssemblyEnv(250, 4, backend="pymunk", dtype=torch.float64, seed=0)
    episodes, worst = 0, 0.0
    for na, nb in drive(a, b, 220):
        assert torch.equal(na["done"], nb["done"])  # same end step
        assert torch.equal(na["info", "outcome"], nb["info", "outcome"])  # same outcome
        worst = max(worst, (na["info", "box_pose"] - nb["info", "box_pose"]).abs().max().item())
        episodes += int(na["done"].sum())
    assert episodes >= 1000
    assert worst <= 1e-6


def test_float32_twin_agrees_with_pymunk():
    e = 1000
    a = SelfAssemblyEnv(e, 4, backend="torch", dtype=torch.float32, seed=0)
    b = SelfAssemblyEnv(e, 4, backend="pymunk", dtype=torch.float64, seed=0)
    end_a = torch.full((e,), -1)
    end_b = torch.full((e,), -1)
    out_a, out_b = torch.zeros(e, dtype=torch.long), torch.zeros(e, dtype=torch.long)
    alive, worst = torch.ones(e, dtype=torch.bool), 0.0
    for t, (na, nb) in enumerate(drive(a, b, 500)):
        da, db = na["done"][:, 0], nb["done"][:, 0]
        running = alive & ~da & ~db
        if running.any():
            diff = (
                na["info", "box_pose"][running, :2].double() - nb["info", "box_pose"][running, :2]
            )
            worst = max(worst, diff.abs().max().item())
        for end, out, d, n in ((end_a, out_a, da, na), (end_b, out_b, db, nb)):
            new = alive & d & (end < 0)
            end[new] = t
            out[new] = n["info", "outcome"][new]
        alive &= ~(da | db)
        if not alive.any():
            break
    same = ((end_a == end_b) & (out_a == out_b)).double().mean().item()
    assert same >= 0.995
    assert worst <= 0.05


def test_batched_impulses_match_pymunk():
    """The numpy pushes of the pymunk back-end are pymunk's apply_impulse_at_local_point."""
    import numpy as np
    import pymunk

    from sosrl.envs.self_assembly.dynamics import PUSH_DIRECTIONS, REGION_CENTRES
    from sosrl.envs.self_assembly.pymunk_backend import apply_impulses

    cfg = SelfAssemblyConfig()
    rng = np.random.default_rng(0)
    e, n = 300, 7
    # Far from the origin, as the worlds are: the arm is a world point minus the position.
    pose = np.column_stack(
        (rng.uniform(0, 1.3e5, e), rng.uniform(0, 1.3e5, e), rng.uniform(-40, 40, e))
    )
    velocity = rng.normal(0, 30, (e, 3))
    actions = rng.integers(0, 6, (e, n))
    a, b = cfg.half_extents
    points = np.array([(ux * a, uy * b) for ux, uy in REGION_CENTRES])
    impulses = np.array(PUSH_DIRECTIONS) * cfg.impulse
    moment = pymunk.moment_for_box(cfg.mass, cfg.box_size)
    ours = apply_impulses(pose, velocity, actions, impulses, points, 1 / cfg.mass, 1 / moment)
    theirs = np.empty_like(ours)
    for i in range(e):
        body = pymunk.Body(cfg.mass, moment)
        body.position, body.angle = tuple(pose[i, :2]), pose[i, 2]
        body.velocity, body.angular_velocity = tuple(velocity[i, :2]), velocity[i, 2]
        for act in actions[i]:
            body.apply_impulse_at_local_point(tuple(impulses[act]), tuple(points[act]))
        theirs[i] = (*body.velocity, body.angular_velocity)
    assert np.abs(ours - theirs).max() <= 1e-9


def test_pymunk_worlds_per_space_changes_nothing(monkeypatch):
    """Grouping the worlds into several pymunk spaces gives the numbers of one space."""
    import numpy as np

    from sosrl.envs.self_assembly import pymunk_backend

    cfg = SelfAssemblyConfig()
    e = 20
    one = pymunk_backend.PymunkWorlds(cfg, e)
    monkeypatch.setattr(pymunk_backend, "WORLDS_PER_SPACE", 7)
    three = pymunk_backend.PymunkWorlds(cfg, e)
    assert (len(one.spaces), len(three.spaces)) == (1, 3)
    x, y, deg = cfg.box_start
    start, still = np.tile((x, y, np.radians(deg)), (e, 1)), np.zeros((e, 3))
    rng = np.random.default_rng(1)
    ended = 0
    for worlds in (one, three):
        worlds.set_state(np.arange(e), start, still)
    for _ in range(150):
        actions = rng.integers(0, 6, (e, 5))
        out_one, out_three = one.step(actions), three.step(actions)
        for got_one, got_three in zip(out_one, out_three, strict=True):
            assert np.array_equal(got_one, got_three)
        done = np.flatnonzero(out_one[2] | out_one[3])
        ended += len(done)
        for worlds in (one, three):
            worlds.set_state(done, start[done], still[done])
    assert ended >= 20


def test_pymunk_checkpoint_resumes_exactly():
    """A fresh pymunk env loaded from a checkpoint continues exactly as the original did."""
    e, n = 40, 3
    g = torch.Generator().manual_seed(2)
    actions = [torch.randint(6, (e, n), generator=g) for _ in range(60)]

    def run(env, td, acts):
        outs = []
        for act in acts:
            td.set(("agents", "action"), act)
            out, td = env.step_and_maybe_reset(td)
            outs.append(out["next"].exclude(("agents", "action")))
        return outs, td

    a = SelfAssemblyEnv(e, n, backend="pymunk", dtype=torch.float64, seed=0)
    _, td = run(a, a.reset(), actions[:30])
    state, carrier = a.checkpoint_state(), td.clone()
    whole, _ = run(a, td, actions[30:])
    b = SelfAssemblyEnv(e, n, backend="pymunk", dtype=torch.float64, seed=9)
    b.reset()
    b.load_checkpoint_state(state)
    resumed, _ = run(b, carrier, actions[30:])
    assert sum(int(o["done"].sum()) for o in whole) >= 10
    for x, y in zip(whole, resumed, strict=True):
        assert (x == y).all()


def test_masked_reset_and_seeding():
    env = SelfAssemblyEnv(4, 2, backend="pymunk", seed=3)
    td = env.reset()
    for _ in range(3):
        td["agents", "action"] = torch.full((4, 2), 2)
        td = env.step(td)["next"]
    before = td.clone()
    td.set("_reset", torch.tensor([[True], [False], [True], [False]]))
    after = env.reset(td)
    assert torch.allclose(after["info", "box_pose"][0], env.params.start_pose)
    assert torch.equal(after["info", "box_pose"][1], before["info", "box_pose"][1])
    assert after["info", "velocity"][0].abs().sum() == 0
    assert after["info", "velocity"][1].abs().sum() > 0
    a = SelfAssemblyEnv(30, 3, seed=5).reset()["agents", "region"]
    b = SelfAssemblyEnv(30, 3, seed=5).reset()["agents", "region"]
    assert torch.equal(a, b)


def test_pymunk_needs_the_cpu_and_backends_are_named():
    with pytest.raises(ValueError, match="backend"):
        SelfAssemblyEnv(2, 2, backend="box2d")
    with pytest.raises(ValueError, match="CPU"):
        SelfAssemblyEnv(2, 2, backend="pymunk", device="cuda")
    env = SelfAssemblyEnv(2, 2, SelfAssemblyConfig(backend="pymunk"))
    assert env.backend == "pymunk"


def test_trains_on_either_backend(tmp_path):
    from sosrl.experiment import load_config
    from sosrl.trainers.loop import train

    for backend in ("torch", "pymunk"):
        cfg = load_config(
            "self_assembly_quick",
            [f"env.backend={backend}", "train.runs=2", "train.episodes=3", "env.max_steps=30"],
        )
        result = train(cfg)
        assert (result.episodes.count == 3).all()
        assert result.networks.in_features == 29 and result.networks.hidden == (64, 128)


def test_random_rollout_under_transforms():
    from torchrl.envs import RewardSum, StepCounter, TransformedEnv

    env = TransformedEnv(SelfAssemblyEnv(8, 3, seed=0), StepCounter())
    env.append_transform(
        RewardSum(in_keys=[("agents", "reward")], out_keys=[("agents", "episode_reward")])
    )
    check_env_specs(env)
    td = env.rollout(50, RandomPolicy(env.action_spec), break_when_any_done=False)
    assert torch.equal(td["next", "step_count"].squeeze(-1), td["next", "info", "step_count"])


def test_frames_and_traces(tmp_path):
    from sosrl.envs.drawing import save_png
    from sosrl.envs.self_assembly.render import render_frame, render_trace

    env = SelfAssemblyEnv(2, 4, seed=0)
    env.reset()
    frame = env.render(world=1)
    assert frame.shape == (800, 800, 3) and frame.dtype.name == "uint8"
    assert tuple(frame[400, 560]) == (120, 140, 170)  # the target, drawn at its pose
    cfg = env.config
    pose = (455.0, 400.0, 1.5708)
    assert (render_frame(cfg, pose, [0], [-1] * 24) != render_frame(cfg, pose, [0], [1] * 24)).any()
    td = env.rollout(40, RandomPolicy(env.action_spec))[0]
    poses = torch.cat((td[:1]["info", "box_pose"], td["next", "info", "box_pose"]))
    path = save_png(render_trace(cfg, poses, every=2), tmp_path / "trace.png")
    assert path.read_bytes().startswith(b"\x89PNG")
    with pytest.raises(ValueError, match="every"):
        render_trace(cfg, poses, every=0)
