"""The authors' implementation's schedule (SPEC §1): a warm-up before learning, an update every
k-th env step, target copies counted in updates, TF1's initialisation and a shorter greedy test.

Known answers on small trainings (R = 2, N = 2, a few dozen env steps), driven one
:func:`~sosrl.trainers.loop.iteration` at a time as the trainer drives them.
"""

import dataclasses

import pytest
import torch
from helpers import EASY_LAYOUT

from sosrl.config import ConfigError
from sosrl.envs.registry import make_env
from sosrl.envs.step import Outcome
from sosrl.experiment import ExperimentConfig, load_config
from sosrl.modules import BatchedDuelingQNet, q_net_for_env
from sosrl.modules.dueling import TF1_BIAS, TF1_WEIGHT_STD
from sosrl.rollouts.protocol import greedy_test_of
from sosrl.streams import run_seeds
from sosrl.trainers.checkpoint import check_belongs, save_checkpoint
from sosrl.trainers.learner import Learner, build_learner, snapshot
from sosrl.trainers.loop import step_learner, train, train_pack
from sosrl.trainers.pack import Pack, difference

SMALL = [*EASY_LAYOUT, "train.runs=2", "train.batch_size=8"]
"""Two runs of two agents on the easy layout, mini-batches of 8."""
HEAVY = ["env.push_threshold=3"]
"""A box two agents cannot move or turn (SPEC §2 push threshold): every episode times out."""


def config(*overrides: str) -> ExperimentConfig:
    return load_config("box_pushing", [*SMALL, *overrides])


def params(learner: Learner) -> list[torch.Tensor]:
    return [p.detach().clone() for p in learner.net.parameters()]


def same(a: list[torch.Tensor], b: list[torch.Tensor]) -> bool:
    return all(torch.equal(x, y) for x, y in zip(a, b, strict=True))


def target_is_online(learner: Learner) -> bool:
    online = learner.loss.value_network_params
    target = learner.loss.target_value_network_params
    return all(torch.equal(online.get(k), target.get(k)) for k in online.keys(True, True))


def optimizer_steps(learner: Learner) -> set[int]:
    """Adam's step count of every parameter (one value when all took the same steps)."""
    return {int(learner.optim.state[p].get("step", 0)) for p in learner.net.parameters()}


def drive(learner: Learner, steps: int, each=None) -> None:
    """``steps`` iterations of the trainer's loop; ``each(step, losses)`` after each."""
    for _ in range(steps):
        step, _, losses = step_learner(learner)
        if each is not None:
            each(step, losses)


def updates_after(t: int, starts: int, every: int, batch: int) -> int:
    """Updates after env step ``t``: steps ``s <= t`` with ``s > starts``, ``s % every == 0``
    and a mini-batch stored (``s >= batch``: one transition per env step)."""
    first = max(starts + 1, batch)
    return max(0, t // every - (first - 1) // every)


@pytest.mark.parametrize(
    ("starts", "every", "first_update", "updates_at_40"),
    [(20, 4, 24, 5), (3, 5, 10, 7), (0, 1, 8, 33)],
)
def test_networks_stay_initial_through_the_warm_up_and_update_every_kth_step(
    starts, every, first_update, updates_at_40
):
    cfg = config(f"train.learning_starts={starts}", f"train.learn_every={every}")
    learner = build_learner(cfg)
    initial = params(learner)
    seen = []

    def each(step: int, losses) -> None:
        updated = losses is not None
        if updated:
            seen.append(step)
        assert same(params(learner), initial) == (step < first_update), step
        assert updated == (step > starts and step % every == 0 and step >= 8), step
        assert optimizer_steps(learner) == {updates_after(step, starts, every, 8)}, step

    drive(learner, 40, each)
    learner.collector.shutdown()
    assert seen[0] == first_update
    assert len(seen) == updates_at_40 == updates_after(40, starts, every, 8)
    assert optimizer_steps(learner) == {updates_at_40}


def test_epsilon_stays_at_eps_init_through_the_warm_up_then_follows_the_shifted_schedule():
    schedule = ["train.eps_init=1.0", "train.eps_end=0.05", "train.eps_steps=20"]
    warm = build_learner(config(*schedule, "train.learning_starts=10"))
    plain = build_learner(config(*schedule))
    eps_warm, eps_plain = [], []
    drive(warm, 45, lambda step, _: eps_warm.append(warm.explore.eps.clone()))
    drive(plain, 35, lambda step, _: eps_plain.append(plain.explore.eps.clone()))
    for learner in (warm, plain):
        learner.collector.shutdown()
    for t, eps in enumerate(eps_warm, 1):  # ε after env step t
        if t <= 10:
            assert float(eps) == 1.0, t
        else:  # bit-identical to the schedule without warm-up, t − 10 steps in
            assert torch.equal(eps, eps_plain[t - 10 - 1]), t
            linear = 1.0 - 0.95 * min(1.0, (t - 10) / 20)
            assert float(eps) == pytest.approx(linear, abs=1e-6), t
    assert float(eps_warm[29]) == pytest.approx(0.05, abs=1e-6)  # step 30 = 10 + 20


def test_with_target_update_unit_update_targets_copy_after_every_kth_update():
    cfg = config(
        "train.learning_starts=4",
        "train.learn_every=2",
        "train.target_update=4",
        "train.target_update_unit=update",
    )
    learner = build_learner(cfg)
    counts, copied = [0], [target_is_online(learner)]  # before any update: the initial copy

    def each(step: int, losses) -> None:
        if losses is not None:
            counts.append(counts[-1] + 1)
            copied.append(target_is_online(learner))

    drive(learner, 31, each)
    learner.collector.shutdown()
    # Updates after env steps 8, 10, …, 30: twelve, the targets copied after the 4th, 8th and
    # 12th (copies every 4 env steps would fall after the 1st, 3rd, 5th, …).
    assert counts[-1] == 12
    assert copied == [u % 4 == 0 for u in range(13)]


def test_target_update_in_updates_is_not_converted_by_the_step_unit():
    agent = ["train.step_unit=agent", "train.target_update=5"]
    per_env = build_learner(config(*agent))
    per_update = build_learner(config(*agent, "train.target_update_unit=update"))
    # torchrl's interval I copies on every (I + 1)-th call (make_target_updater).
    assert per_env.target.value_network_update_interval == 3 - 1  # ceil(5 / N), N = 2
    assert per_update.target.value_network_update_interval == 5 - 1
    for learner in (per_env, per_update):
        learner.collector.shutdown()


def test_tf1_init_draws_normal_weights_of_std_0_3_and_biases_of_0_1():
    net = BatchedDuelingQNet(5, 3, 9, (16,), seeds=run_seeds(0, 5), init="tf1")
    weights = torch.cat([w.detach().reshape(-1) for w in net.weights])  # 5·3·(9·16 + 16·7)
    assert weights.std().item() == pytest.approx(TF1_WEIGHT_STD, abs=0.015)
    assert weights.mean().item() == pytest.approx(0.0, abs=0.03)
    beyond = (weights.abs() > 2 * TF1_WEIGHT_STD).float().mean().item()
    assert 0.03 < beyond < 0.065  # not truncated at 2σ: a normal has 4.6 % out there
    for b in net.biases:
        assert torch.equal(b, torch.full_like(b, TF1_BIAS))  # hidden layer and both heads
    assert TF1_WEIGHT_STD == 0.3 and TF1_BIAS == 0.1


def test_tf1_init_is_each_runs_own_whatever_the_runs_beside_it():
    three = BatchedDuelingQNet(3, 2, 9, (16,), seeds=[10, 11, 12], init="tf1")
    five = BatchedDuelingQNet(5, 2, 9, (16,), seeds=[10, 11, 12, 13, 14], init="tf1")
    again = BatchedDuelingQNet(3, 2, 9, (16,), seeds=[10, 11, 12], init="tf1")
    other = BatchedDuelingQNet(3, 2, 9, (16,), seeds=[20, 21, 22], init="tf1")
    torch_init = BatchedDuelingQNet(3, 2, 9, (16,), seeds=[10, 11, 12])
    for w3, w5, wa, wo, wt in zip(
        three.weights, five.weights, again.weights, other.weights, torch_init.weights, strict=True
    ):
        assert torch.equal(w3, w5[:6]) and torch.equal(w3, wa)  # same seed, same weights
        assert not torch.equal(w3, wo) and not torch.equal(w3, wt)
        assert not torch.equal(w3[0:2], w3[2:4])  # runs differ
        assert not torch.equal(w3[0], w3[1])  # and a run's agents
    with pytest.raises(ValueError, match="init must be one of"):
        BatchedDuelingQNet(1, 1, 9, init="xavier")


def test_train_init_reaches_the_trainers_networks():
    learner = build_learner(config("train.init=tf1"))
    env = make_env("box_pushing", 2, 2, learner.pack.base.env)
    expected = q_net_for_env(env, (16,), seeds=run_seeds(0, 2), init="tf1")
    assert same(params(learner), [p.detach() for p in expected.parameters()])
    assert (learner.net.biases[0] == TF1_BIAS).all()
    learner.collector.shutdown()


@pytest.mark.parametrize(("unit", "limit"), [("env", 60), ("agent", 30)])
def test_greedy_max_steps_caps_the_greedy_test(unit, limit):
    cfg = config(*HEAVY, f"train.step_unit={unit}")
    net = q_net_for_env(make_env("box_pushing", 2, 2, cfg.env), (16,), seeds=run_seeds(0, 2))
    whole = greedy_test_of(cfg, net, cfg.seed)
    assert whole.length.tolist() == [limit, limit]  # env.max_steps (of step_unit) = 60
    assert (whole.outcome == Outcome.TIME_LIMIT).all()
    capped_cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, greedy_max_steps=7))
    capped = greedy_test_of(capped_cfg, net, cfg.seed)
    assert capped.length.tolist() == [7, 7]  # env steps, whatever step_unit is
    assert (capped.outcome == Outcome.TIME_LIMIT).all()


def test_greedy_max_steps_caps_the_end_of_training_greedy_test():
    cfg = config(*HEAVY, "train.env_steps=5", "train.greedy_max_steps=9")
    result = train(cfg)
    assert result.greedy.length.tolist() == [9, 9]
    assert result.episodes.count.tolist() == [0, 0]  # training episodes run to 60


@pytest.mark.parametrize(
    ("override", "field"),
    [
        ("train.learn_every=0", "train.learn_every"),
        ("train.learning_starts=-1", "train.learning_starts"),
        ("train.greedy_max_steps=-5", "train.greedy_max_steps"),
        ("train.target_update_unit=episode", "train.target_update_unit"),
        ("train.init=xavier", "train.init"),
    ],
)
def test_bad_schedule_values_are_refused_naming_the_field(override, field):
    with pytest.raises(ConfigError) as err:
        load_config("box_pushing", [override])
    message = str(err.value)
    assert message.startswith(field) and override.split("=")[1] in message
    assert "\n" not in message


def _iteration_before_the_schedule(learner: Learner, batch, batch_size: int):
    """The trainer's step as it was before these keys (a copy): the reference of the
    defaults."""
    learner.env_steps += 1
    learner.buffer.add_step(batch)
    learner.explore.step(1)  # this learner's module does not anneal itself (not step_learner's)
    just_done = learner.log.record(batch) | learner.log.stop(learner.env_steps)
    if just_done.any():
        snapshot(learner.final, learner.net, just_done)
    if learner.buffer.filled >= batch_size:
        drawn = learner.buffer.draw()
        learner.update(learner.buffer.stored, *drawn)
    learner.target.step()


def test_the_defaults_train_as_before_the_schedule_keys():
    explicit = [
        "train.learning_starts=0",
        "train.learn_every=1",
        "train.target_update_unit=env",
        "train.init=torch",
        "train.greedy_max_steps=0",
        "train.target_update=7",
    ]
    # ε anneals in 20 env steps: one anneal step more or less changes many of the draws.
    fast = ["train.target_update=7", "train.eps_steps=20"]
    assert config(*explicit) == config("train.target_update=7")
    now, before = build_learner(config(*explicit, fast[1])), build_learner(config(*fast))
    drive(now, 40)
    batches = iter(before.collector)
    for _ in range(40):
        _iteration_before_the_schedule(before, next(batches), 8)
    for learner in (now, before):
        learner.collector.shutdown()
    assert same(params(now), params(before))
    assert torch.equal(now.buffer.stored, before.buffer.stored)  # every action and outcome
    for k in now.loss.target_value_network_params.keys(True, True):
        assert torch.equal(
            now.loss.target_value_network_params.get(k),
            before.loss.target_value_network_params.get(k),
        )
    assert torch.equal(now.explore.eps, before.explore.eps)
    assert now.target.counter == before.target.counter
    assert optimizer_steps(now) == optimizer_steps(before) == {33}


def test_an_iterations_clock_sees_draws_and_updates_at_the_update_steps_only():
    learner = build_learner(config("train.learning_starts=10", "train.learn_every=3"))
    marks: list[str] = []
    for _ in range(15):
        step_learner(learner, marks.append)
    learner.collector.shutdown()
    idle = ["collector", "store", "bookkeeping", "target"]
    learning = ["collector", "store", "bookkeeping", "draw", "update", "target"]
    assert marks == idle * 11 + learning + idle * 2 + learning  # updates after steps 12, 15


AUTHORS = [
    "train.learning_starts=20",
    "train.learn_every=3",
    "train.target_update=3",
    "train.target_update_unit=update",
    "train.init=tf1",
    "train.greedy_max_steps=9",
    "train.episodes=1000",
    "train.env_steps=60",
]
"""The authors' schedule, scaled down: a training of 60 env steps, updates from step 21."""


@pytest.mark.parametrize("at", [12, 31], ids=["mid-warm-up", "after-warm-up"])
def test_kill_and_resume_with_the_schedule_keys_gives_the_uninterrupted_result(tmp_path, at):
    cfg = config(*AUTHORS)
    whole = train(cfg)
    learner = build_learner(cfg)
    drive(learner, at)  # the trainer's loop up to a checkpoint at env step `at`
    assert not learner.log.finished.any()
    assert optimizer_steps(learner) == {updates_after(at, 20, 3, 8)}
    assert learner.target.counter == (1 if at > 20 else 0)  # 4 updates by step 31
    path = save_checkpoint(learner, tmp_path / "checkpoint.pt")
    learner.collector.shutdown()
    resumed = train(cfg, checkpoint=path, resume=True)
    assert resumed.env_steps == whole.env_steps == 60
    assert same(list(resumed.networks.parameters()), list(whole.networks.parameters()))
    for name in ("returns", "lengths", "outcomes", "count"):
        assert torch.equal(getattr(resumed.episodes, name), getattr(whole.episodes, name)), name
    for name in ("outcome", "length", "returns", "poses"):
        assert torch.equal(getattr(resumed.greedy, name), getattr(whole.greedy, name)), name
    assert (whole.greedy.length <= 9).all()


def test_a_checkpoint_without_the_schedule_keys_resumes_under_their_defaults(tmp_path):
    learner = build_learner(config())
    learner.env_steps = 3
    path = save_checkpoint(learner, tmp_path / "c.pt")
    learner.collector.shutdown()
    state = torch.load(path, weights_only=True)
    for key in ("learning_starts", "learn_every", "target_update_unit", "init"):
        del state["configs"][0]["train"][key]  # as an older sosrl wrote it
    del state["configs"][0]["train"]["greedy_max_steps"]
    torch.save(state, path)
    assert check_belongs(path, [config()]) == 3
    with pytest.raises(ValueError, match=r"train\.learn_every 1 -> 5"):
        check_belongs(path, [config("train.learn_every=5")])


def test_cells_with_the_schedule_keys_pack_as_alone_and_differing_ones_do_not():
    cells = (config(*AUTHORS, "env.w_f=0"), config(*AUTHORS, "env.w_f=10", "seed=1"))
    packed = train_pack(Pack(cells))
    for cell, result in zip(cells, packed, strict=True):
        alone = train(cell)
        assert same(list(result.networks.parameters()), list(alone.networks.parameters()))
        assert torch.equal(result.episodes.returns, alone.episodes.returns)
        assert torch.equal(result.greedy.length, alone.greedy.length)
    assert difference(cells[0], config(*AUTHORS, "train.learn_every=5")) == "train.learn_every"
    with pytest.raises(ValueError, match=r"differs from cell 0 in train\.init"):
        Pack((cells[0], config(*AUTHORS, "train.init=torch")))


def test_cells_differing_in_the_greedy_tests_cap_pack_and_each_keeps_its_own_test():
    # The cap changes no training step, so the cells share one training; each cell's greedy
    # test still ends at its own cap (an immovable box: every test episode times out).
    cells = (
        config(*HEAVY, "train.env_steps=20"),
        config(*HEAVY, "train.env_steps=20", "train.greedy_max_steps=9"),
    )
    assert difference(*cells) is None
    packed = train_pack(Pack(cells))
    for cell, result in zip(cells, packed, strict=True):
        alone = train(cell)
        assert same(list(result.networks.parameters()), list(alone.networks.parameters()))
        assert torch.equal(result.greedy.length, alone.greedy.length)
    assert [r.greedy.length.tolist() for r in packed] == [[60, 60], [9, 9]]
