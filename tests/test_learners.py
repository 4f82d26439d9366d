"""The learners beside IQL (SPEC §1 "Learners"): known answers, the team loss by hand, QMIX's
monotonic mixer, and the independence of runs for every learner."""

import functools
import math

import pytest
import torch
from helpers import EASY_LAYOUT, assert_packed_as_alone, needs_compiler
from tensordict.nn import TensorDictModule
from torchrl.modules.models.multiagent import Mixer, VDNMixer

from sosrl.config import ConfigError
from sosrl.envs import BoxPushingEnv
from sosrl.experiment import TrainConfig, load_config
from sosrl.experiment.learners import LEARNERS as REGISTRY
from sosrl.experiment.learners import offering
from sosrl.modules import q_actor
from sosrl.modules.dueling import BatchedDuelingQNet, with_agent_ids
from sosrl.modules.mixers import PerRunQMixer
from sosrl.modules.shared import SharedDuelingQNet
from sosrl.streams import run_seeds
from sosrl.trainers.components import loss_value_network, make_optimizer, make_update
from sosrl.trainers.learners import (
    SPECS,
    make_learner_loss,
    make_networks,
    per_network_losses,
    trained_parameters,
    unpacker,
)
from sosrl.trainers.loop import train
from sosrl.trainers.replay import transition_width
from sosrl.trainers.team_loss import TeamQLoss, unpack_team

LEARNERS = ("iql", "vdn", "qmix", "shared")
SMALL = [
    *EASY_LAYOUT,
    "env.max_steps=30",
    "train.runs=3",
    "train.episodes=6",
    "train.env_steps=150",
    "train.batch_size=8",
]


def _trained(learner: str, *overrides: str):
    return train(load_config("box_pushing", [*SMALL, f"train.learner={learner}", *overrides]))


def _same_training(a, b) -> bool:
    nets = zip(a.networks.parameters(), b.networks.parameters(), strict=True)
    episodes = ("returns", "lengths", "outcomes", "count")
    return (
        all(torch.equal(x, y) for x, y in nets)
        and all(torch.equal(getattr(a.episodes, k), getattr(b.episodes, k)) for k in episodes)
        and torch.equal(a.greedy.outcome, b.greedy.outcome)
    )


def test_every_learner_is_one_registry_entry_with_one_spec():
    assert tuple(REGISTRY) == LEARNERS and SPECS.keys() == REGISTRY.keys()
    assert all(SPECS[n].traits is REGISTRY[n] for n in LEARNERS)
    # What the config allows, read off the entries (SPEC §1 "Learners").
    assert offering("double_dqn") == ("iql", "shared") and offering("agent_ids") == ("shared",)
    assert offering("needs_state") == ("qmix",) and offering("same_rows") == ("vdn", "qmix")


@pytest.mark.parametrize(
    "overrides, field, problem",
    [
        (
            ["train.learner=dqn"],
            "train.learner",
            "must be one of \\('iql', 'vdn', 'qmix', 'shared'\\)",
        ),
        (["train.agent_ids=3"], "train.agent_ids", "needs train.learner: shared \\(not iql\\)"),
        (["train.learner=vdn", "train.double_dqn=true"], "train.double_dqn", "not offered"),
    ],
)
def test_a_learners_constraints_come_from_its_entry(overrides, field, problem):
    with pytest.raises(ConfigError, match=f"^{field}: .*{problem}"):
        load_config("box_pushing", overrides)


@pytest.mark.parametrize(
    "compiled", [False, pytest.param(True, marks=[pytest.mark.slow, needs_compiler])]
)
@pytest.mark.parametrize("learner", ["vdn", pytest.param("shared", marks=pytest.mark.slow)])
def test_with_one_agent_vdn_and_shared_train_exactly_as_iql(learner, compiled):
    """One agent: the team value is its value, the shared network its own network."""
    one = ["n_agents=1", f"train.compile={str(compiled).lower()}"]
    iql, other = _trained("iql", *one), _trained(learner, *one)
    assert _same_training(iql, other)
    assert iql.episodes.count.min() > 0 and iql.env_steps == 150


def test_qmix_agent_networks_start_as_iqls():
    """The mixer's weights come from a stream of their own: a run's agent networks are drawn
    as an iql run's of the same seed."""
    env, seeds = BoxPushingEnv(3, 2, seed=0), run_seeds(0, 3)
    starts = [make_networks(env, TrainConfig(runs=3, learner=k), seeds) for k in ("iql", "qmix")]
    for a, b in zip(starts[0].params.parameters(), starts[1].params.parameters(), strict=True):
        assert torch.equal(a, b)


def team_batch(runs, agents, batch, *, terminated, seed=0):
    """A team mini-batch: packed rows ``[B, R, N, W]``, the team's reward and flags the same
    for all of a run's agents (as the env writes them)."""
    g = torch.Generator().manual_seed(seed)
    f = 9
    rows = torch.rand(batch, runs, agents, transition_width(f), generator=g, dtype=torch.float64)
    rows[..., f] = torch.randint(6, (batch, runs, agents), generator=g).double()
    rows[..., 2 * f + 1] = torch.randn(batch, runs, 1, generator=g, dtype=torch.float64)
    rows[..., 2 * f + 2 :] = float(terminated)
    state = rows[..., :1, :f]  # every agent observes the state (SPEC §1)
    rows[..., :f] = state
    rows[..., f + 1 : 2 * f + 1] = rows[..., :1, f + 1 : 2 * f + 1]
    return rows


def team_pieces(learner, runs=3, agents=2, **kw):
    env = BoxPushingEnv(runs, agents, seed=0, dtype=torch.float64)
    tc = TrainConfig(runs=runs, learner=learner, **kw)
    seeds = run_seeds(0, runs)
    networks = make_networks(env, tc, seeds)
    actor = q_actor(networks.team, env.full_action_spec)
    return networks, make_learner_loss(actor, networks, tc, seeds)


@pytest.mark.parametrize("terminated", [False, True])
def test_the_vdn_loss_of_a_batch_is_the_team_td_error_by_hand(terminated):
    networks, loss = team_pieces("vdn")
    rows = team_batch(3, 2, 4, terminated=terminated)
    out = loss(unpack_team(rows))["loss"]  # [B, R]
    net, f = networks.params, 9
    with torch.no_grad():
        q = net(rows[..., :f]).gather(-1, rows[..., f].long()[..., None])[..., 0]  # [B, R, N]
        next_max = net(rows[..., f + 1 : 2 * f + 1]).max(-1).values  # the target == online
        r = rows[..., 0, 2 * f + 1]  # the team reward itself, not N times it
        y = r + 0.99 * (1.0 - float(terminated)) * next_max.sum(-1)
    assert out.shape == (4, 3)
    assert torch.allclose(out, (q.sum(-1) - y) ** 2)


def test_the_qmix_mixer_is_monotonic_in_every_agents_value():
    mixer = PerRunQMixer(4, 3, 9, 8, seeds=run_seeds(1, 4), dtype=torch.float64)
    g = torch.Generator().manual_seed(0)
    q = torch.randn(64, 4, 3, 1, generator=g, dtype=torch.float64, requires_grad=True)
    state = torch.randn(64, 4, 9, generator=g, dtype=torch.float64)
    total = mixer(q, state)
    assert total.shape == (64, 4, 1)
    (grad,) = torch.autograd.grad(total.sum(), q)
    assert (grad >= 0).all() and (grad > 0).any()
    # Raising one agent's value never lowers the team's.
    raised = q.detach().clone()
    raised[:, :, 1] += 0.5
    assert (mixer(raised, state) >= total.detach()).all()


class SumWithState(Mixer):
    """A mixer that reads the state, as QMIX's does, and sums the agents' values."""

    def __init__(self, agents):
        super().__init__(n_agents=agents, needs_state=True, state_shape=(9,), device="cpu")

    def mix(self, chosen_action_value, state):
        return chosen_action_value.sum(dim=-2)


def test_qmix_with_a_sum_for_its_mixer_is_vdn():
    networks, vdn = team_pieces("vdn")
    local = loss_value_network(q_actor(networks.team, BoxPushingEnv(3, 2).full_action_spec), False)
    summing = TensorDictModule(
        SumWithState(2),
        in_keys=[("agents", "chosen_action_value"), "state"],
        out_keys=["chosen_action_value"],
    )
    qmix_as_sum = TeamQLoss(local, summing, gamma=0.99)
    rows = team_batch(3, 2, 5, terminated=False, seed=2)
    assert torch.equal(qmix_as_sum(unpack_team(rows))["loss"], vdn(unpack_team(rows))["loss"])
    assert isinstance(vdn.mixer_network.module, VDNMixer)


@pytest.mark.parametrize(
    "compiled", [False, pytest.param(True, marks=[pytest.mark.slow, needs_compiler])]
)
@pytest.mark.parametrize("learner", ["vdn", "qmix", "shared"])
def test_one_runs_data_never_moves_another_runs_parameters(learner, compiled):
    """The learner's own update (eager and compiled) on packed storage, mixers included."""
    runs, agents, batch = 3, 2, 4
    g = torch.Generator().manual_seed(0)
    stored = torch.rand(10, runs * agents, transition_width(9), generator=g, dtype=torch.float64)
    stored[..., 9] = torch.randint(6, (10, runs * agents), generator=g)  # actions
    stored[..., -2:] = 0.0  # not done, not terminated
    rows = torch.randint(10, (runs, 1, batch), generator=g).expand(runs, agents, batch)
    rows = rows.reshape(-1)  # the same rows for a run's agents, as a team learner draws
    cols = torch.arange(runs * agents).repeat_interleave(batch)

    def updated(data):
        networks, loss = team_pieces(learner, runs, agents)
        params = trained_parameters(networks, loss)
        reduce = functools.partial(per_network_losses, batch_size=batch, runs=runs, learner=learner)
        update = make_update(
            loss,
            make_optimizer(params, 1e-3),
            batch,
            runs,
            agents,
            compile=compiled,
            unpack=unpacker(learner),
            reduce=reduce,
        )
        for _ in range(3):
            update(data, rows, cols)
        return [p.detach().clone() for p in params]

    other = stored.clone()
    other[:, 2:4, 19] += 5.0  # run 1's rewards change (its agents are columns 2 and 3)
    other[:, 2:4, :9] += 0.3  # and its observations
    for a, b in zip(updated(stored), updated(other), strict=True):
        per_run = a.shape[0] // runs  # networks (or mixers) of a run: N, or 1
        mine = slice(per_run, 2 * per_run)
        assert torch.equal(a[:per_run], b[:per_run]) and torch.equal(
            a[2 * per_run :], b[2 * per_run :]
        )
        assert not torch.equal(a[mine], b[mine])


@pytest.mark.parametrize(
    "learner",
    [
        "qmix",
        pytest.param("vdn", marks=pytest.mark.slow),
        pytest.param("shared", marks=pytest.mark.slow),
    ],
)
def test_runs_train_alike_however_many_runs_train_beside_them(learner):
    few = _trained(learner, "n_agents=3")
    many = _trained(learner, "n_agents=3", "train.runs=7")
    for name in ("returns", "lengths", "outcomes", "count"):
        assert torch.equal(getattr(few.episodes, name), getattr(many.episodes, name)[:3]), name
    for a, b in zip(few.networks.parameters(), many.networks.parameters(), strict=True):
        assert torch.equal(a, b[: 3 * 3])
    # And different seeds really differ.
    assert not torch.equal(many.networks.weights[0][:3], many.networks.weights[0][3:6])


@pytest.mark.parametrize(
    "learner",
    [
        pytest.param("vdn", marks=pytest.mark.slow),
        "qmix",
        pytest.param("shared", marks=pytest.mark.slow),
    ],
)
def test_packed_cells_train_as_if_alone(learner, tmp_path):
    argv = [
        "train",
        *SMALL,
        "train.runs=2",
        "train.episodes=3",
        f"train.learner={learner}",
        f"train.out_dir={tmp_path}",
        "--no-progress",
    ]
    assert_packed_as_alone(argv, "env.w_f", (0, 10), tmp_path)


def test_a_shared_network_is_one_per_run_and_deploys_as_n_copies_with_their_indices():
    core = BatchedDuelingQNet(2, 1, 9, (8,), agent_ids=4, seeds=[5, 6])
    shared = SharedDuelingQNet(core, 3)
    obs = torch.rand(7, 2, 3, 9)
    q = shared(obs)
    team = shared.deployed()
    assert (team.n_runs, team.n_agents, team.agent_ids) == (2, 3, 4)
    assert torch.allclose(team(obs), q, atol=1e-6)
    # Agent m of a team reads one-hot m after its observation.
    ids = with_agent_ids(torch.zeros(1, 3, 2), 4)
    assert torch.equal(ids[0, :, 2:], torch.eye(3, 4))
    # All agents act on one network: without indices, the same observation, the same values.
    plain = SharedDuelingQNet(BatchedDuelingQNet(2, 1, 9, (8,)), 3)
    same = plain(obs[:, :, :1].expand(7, 2, 3, 9))
    assert torch.equal(same[:, :, 0], same[:, :, 2])
    told_apart = shared(obs[:, :, :1].expand(7, 2, 3, 9))  # with indices, they may differ
    assert not torch.equal(told_apart[:, :, 0], told_apart[:, :, 2])
    with pytest.raises(ValueError, match="padded to 4"):
        team.select(torch.zeros(1, 5, dtype=torch.long))


def test_qmix_is_refused_for_a_task_without_a_state(monkeypatch):
    import dataclasses

    from sosrl.config import ConfigError
    from sosrl.envs import registry

    stateless = dataclasses.replace(registry.TASKS["box_pushing"], state=False)
    monkeypatch.setitem(registry.TASKS, "box_pushing", stateless)
    with pytest.raises(ConfigError, match=r"train\.learner: .*offers none"):
        load_config("box_pushing", ["train.learner=qmix"])
    load_config("box_pushing", ["train.learner=vdn"])  # a sum needs no state


@pytest.mark.parametrize("task", ["box_pushing", "self_assembly"])
def test_every_agent_observes_the_state_the_mixer_reads(task):
    """QMIX's state is agent 0's observation (SPEC §1): every agent's must be the same."""
    from sosrl.envs.registry import TASKS, make_env

    assert TASKS[task].state
    env = make_env(task, 4, 3, seed=0)
    td = env.rollout(5)
    obs = td["next", "agents", "observation"]  # [E, T, N, F]
    assert torch.equal(obs, obs[..., :1, :].expand_as(obs))


class _Stop(Exception):
    pass


@pytest.mark.parametrize(
    "learner",
    [
        "qmix",
        pytest.param("shared", marks=pytest.mark.slow),
        pytest.param("vdn", marks=pytest.mark.slow),
    ],
)
def test_a_training_stopped_after_a_checkpoint_resumes_to_the_uninterrupted_result(
    learner, tmp_path, monkeypatch
):
    """The checkpoint holds what the learner trains: its mixer and target mixer too."""
    import sosrl.trainers.loop as trainer

    extra = ["train.agent_ids=4"] if learner == "shared" else []
    cfg = load_config(
        "box_pushing",
        [*SMALL, f"train.learner={learner}", "train.checkpoint_every=60", *extra],
    )
    whole = train(cfg)
    save = trainer.save_checkpoint

    def save_and_stop(learner_, path):
        save(learner_, path)
        raise _Stop

    monkeypatch.setattr(trainer, "save_checkpoint", save_and_stop)
    with pytest.raises(_Stop):
        train(cfg, checkpoint=tmp_path / "checkpoint.pt")
    monkeypatch.undo()
    state = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    assert state["env_steps"] == 60
    steps = []
    step = trainer.iteration
    monkeypatch.setattr(trainer, "iteration", lambda *a, **k: steps.append(1) or step(*a, **k))
    resumed = train(cfg, checkpoint=tmp_path / "checkpoint.pt", resume=True)
    assert len(steps) == whole.env_steps - 60 > 0  # it went on from the checkpoint
    assert _same_training(whole, resumed)


def test_a_shared_run_with_agent_indices_trains_tests_and_plays_from_the_cli(tmp_path, capsys):
    from sosrl.cli import main
    from sosrl.modules import load_networks

    argv = [
        "train",
        *SMALL,
        "train.runs=2",
        "train.learner=shared",
        "train.agent_ids=4",
        "train.eval_every=3",
        "train.eval_team_sizes=[1,4]",
        f"train.out_dir={tmp_path}",
        "train.name=shared",
        "--no-progress",
    ]
    assert main(argv) == 0
    run = tmp_path / "shared"
    nets = load_networks(run / "networks.pt")
    assert (nets.n_runs, nets.n_agents, nets.agent_ids) == (2, 2, 4)
    # A run's two agents are copies of its one network (they differ by their index alone).
    assert all(torch.equal(p[0], p[1]) for p in nets.parameters())
    assert main(["eval", str(run), "--team-sizes", "1,3,4", "--sets", "2", "--episodes", "2",
                 "--no-progress"]) == 0  # fmt: skip
    assert main(["play", str(run), "--team-size", "3", "--out", str(tmp_path / "a.gif")]) == 0
    assert main(["doctor", str(run)]) == 0
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run / "tb"))
    events.Reload()
    losses = [e.value for e in events.Scalars("train/loss")]  # one mean over the run's agents
    assert losses and all(math.isfinite(v) for v in losses[1:])
    capsys.readouterr()
    # Larger teams than the indices hold are refused in one line, before anything is played.
    assert main(["eval", str(run), "--team-sizes", "5", "--force", "--no-progress"]) == 2
    assert main(["play", str(run), "--team-size", "5", "--out", str(tmp_path / "b.gif")]) == 2
    err = capsys.readouterr().err
    assert "--team-sizes" in err and "--team-size" in err and "padded to 4" in err
    assert not (tmp_path / "b.gif").exists()


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
@pytest.mark.parametrize("learner", ["vdn", "qmix", "shared"])
def test_every_learner_trains_on_cuda(learner):
    from sosrl.trainers.learner import build_learner
    from sosrl.trainers.loop import step_learner

    cfg = load_config(
        "box_pushing",
        [
            *EASY_LAYOUT,
            "train.runs=3",
            "n_agents=2",
            "train.device=cuda",
            f"train.learner={learner}",
        ],
    )
    built = build_learner(cfg)
    params = trained_parameters_of(built)
    start = [p.detach().clone() for p in params]
    for _ in range(40):
        losses = step_learner(built)[2]
    built.collector.shutdown()
    assert losses.device.type == "cuda" and losses.shape == (3,) and losses.isfinite().all()
    for p, p0 in zip(params, start, strict=True):
        assert p.device.type == "cuda" and not torch.equal(p, p0)  # every layer trained


def trained_parameters_of(built) -> list[torch.Tensor]:
    """What the optimizer of a built learner steps."""
    return [p for group in built.optim.param_groups for p in group["params"]]


def test_the_qmix_target_mixer_is_copied_with_the_agent_networks():
    from sosrl.trainers.components import make_target_updater

    networks, loss = team_pieces("qmix")
    updater = make_target_updater(loss, 3)
    online = [*loss.mixer_network.parameters()]
    for step in range(1, 7):
        with torch.no_grad():
            for p in [*online, *networks.params.parameters()]:
                p.add_(1.0)  # everything trained moves every step
        updater.step()
        target = loss.target_mixer_network_params.flatten_keys()
        target_nets = loss.target_local_value_network_params.flatten_keys()
        copied = all(torch.equal(t, o) for t, o in zip(target.values(), online, strict=True))
        nets_copied = all(
            torch.equal(t, o)
            for t, o in zip(target_nets.values(), networks.params.parameters(), strict=True)
        )
        assert copied == nets_copied == (step % 3 == 0), step
