"""Independent deep Q-learning of many runs at once (SPEC §1), from TorchRL's own components.

``R`` runs of a team of ``N`` agents train together: the env holds one world per run, the
Q-module one network per (run, agent), the replay buffer one memory per (run, agent). A
``Collector`` steps all worlds with the ε-greedy policy one step at a time; after every step (or
every ``train.learn_every``-th, after a warm-up of ``train.learning_starts`` steps) each network
takes one gradient step on its own mini-batch of its own memory (``DQNLoss`` with a TD(0)
target, reduced per network so that no run rescales another's gradient), Adam updates all
weights elementwise, and ``HardUpdate`` copies every network into its target every
``target_update`` env steps (or updates). With an update every ``learn_every``-th env step the
collector collects the steps between two updates in one batch, which the loop applies one env
step at a time (:mod:`~sosrl.trainers.batches`). Runs share no data: see the tests for the
proof.
Once at most ``train.drop_finished`` of the runs stepped have episodes left, the finished ones
stop being stepped: the others go on in a learner of their own
(:mod:`~sosrl.trainers.compact`), exactly as they would have (eager; compiled, to float
rounding).
The other learners of SPEC §1 (``train.learner``: VDN, QMIX, one network shared by a run's
agents) run through the same loop; :mod:`~sosrl.trainers.learners` says what each trains.

:func:`train` reads top to bottom and returns its result; it writes nothing but the checkpoint
it is given. :func:`train_pack` trains several cells as one (:mod:`~sosrl.trainers.pack`), each
cell's result as if trained alone. :mod:`~sosrl.trainers.learner` builds the pieces;
:mod:`sosrl.rundir` writes a run directory around a training.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import torch

from sosrl.experiment import ExperimentConfig, TrainConfig
from sosrl.modules.dueling import BatchedDuelingQNet
from sosrl.progress import progress_bar
from sosrl.rollouts.episode import EpisodeResult
from sosrl.rollouts.protocol import greedy_test_of
from sosrl.trainers.batches import Collected, whole
from sosrl.trainers.checkpoint import checkpoint_runs, load_checkpoint, save_checkpoint
from sosrl.trainers.compact import compacted, should_drop
from sosrl.trainers.episodes import EpisodeLog
from sosrl.trainers.hooks import EvalHook, HookContext, run_hooks, stock_hooks
from sosrl.trainers.learner import Learner, build_learner, snapshot
from sosrl.trainers.pack import Pack
from sosrl.trainers.scalars import Throughput, log_scalars, mean_q, of_training_runs


@dataclass
class TrainResult:
    """What a training produced (for a pack: each cell's share)."""

    networks: BatchedDuelingQNet
    """Each run's networks at the end of its last budgeted episode (or of ``train.env_steps``)."""
    episodes: EpisodeLog
    greedy: EpisodeResult
    """The greedy test of every run's final networks (SPEC §4), one world per run."""
    env_steps: int
    evaluations: list[dict[str, float]] = field(default_factory=list)
    """What the evaluation hooks returned, in order (the last on the final networks)."""


def train(
    cfg: ExperimentConfig,
    *,
    checkpoint: Path | None = None,
    resume: bool = False,
    progress: bool = False,
    logger=None,
    hooks: Sequence[EvalHook] = (),
) -> TrainResult:
    """Train ``cfg.train.runs`` independent runs of ``cfg.n_agents`` agents on ``cfg.task``.

    Args:
        cfg: the resolved config (task, team size, env and training parameters, seed).
        checkpoint: where the training's state is saved every ``train.checkpoint_every`` env
            steps and at the end (nothing is saved when None).
        resume: continue from ``checkpoint`` rather than start afresh.
        progress: a progress bar with ETA on the terminal.
        logger: a ``torch.utils.tensorboard.SummaryWriter`` (optional).
        hooks: evaluation hooks (see :mod:`~sosrl.trainers.hooks`), called with the stock
            ones that ``train.eval_every`` asks for.

    Returns:
        The final networks, the episode log, the greedy test and the hooks' results.
    """
    loggers = None if logger is None else [logger]
    (result,) = train_pack(
        Pack((cfg,)),
        checkpoint=checkpoint,
        resume=resume,
        progress=progress,
        loggers=loggers,
        hooks=hooks,
    )
    return result


def train_pack(
    pack: Pack,
    *,
    checkpoint: Path | None = None,
    resume: bool = False,
    progress: bool = False,
    loggers: Sequence | None = None,
    pack_logger=None,
    hooks: Sequence[EvalHook] = (),
) -> list[TrainResult]:
    """Train the cells of ``pack`` as one training; returns each cell's result, the same as
    :func:`train` of the cell alone gives (bit-identical on CPU).

    ``loggers`` are one TensorBoard writer per cell (each logs its cell's episodes, loss and
    hooks); ``pack_logger`` gets the training's throughput (the first cell's writer when None).
    The other arguments are :func:`train`'s.
    """
    tc = pack.base.train
    hooks_of = [[*stock_hooks(c), *hooks] for c in pack.cells]
    loggers = list(loggers) if loggers is not None else [None] * len(pack.cells)
    perf_logger = pack_logger if pack_logger is not None else loggers[0]
    learner = _start(pack, checkpoint, resume)
    runs = pack.runs
    speed, last_shown = Throughput(), 0.0
    last_loss = last_q = None
    every = tc.eval_every or 1
    # Each cell's evaluations come when its own slowest run has done the next multiple of
    # train.eval_every episodes, as when it trains alone.
    slices = pack.slices()
    next_eval = [(int(learner.log.count[sl].min()) // every + 1) * every for sl in slices]
    initial = learner.log.progress(learner.env_steps)
    bar = progress_bar(
        runs * learner.log.budget, "episodes", "ep", enabled=progress, initial=initial
    )
    writers = {*loggers, perf_logger} - {None}

    with bar:
        while not learner.log.finished.all():  # at once when resuming a finished training
            step, drawn, losses = step_learner(learner)
            speed.step(len(learner.runs))
            _evaluate_cells(learner, slices, hooks_of, loggers, next_eval, step)
            if step % tc.log_every == 0 and writers:
                if drawn is not None:
                    q = mean_q(learner.q_net, learner.buffer.stored, drawn)
                    last_loss, last_q = (
                        of_training_runs(learner, losses),
                        of_training_runs(learner, q),
                    )
                rates = speed.window()
                log_scalars(learner, loggers, perf_logger, step, last_loss, last_q, rates)
            if should_drop(learner):  # the finished runs cost nothing from here on
                learner = compacted(learner)
            if checkpoint is not None and tc.checkpoint_every and step % tc.checkpoint_every == 0:
                for writer in writers:  # what was logged up to the checkpoint survives a kill
                    writer.flush()
                save_checkpoint(learner, checkpoint)
            if not bar.disable and time.perf_counter() - last_shown > 0.5:
                last_shown = time.perf_counter()
                bar.set_postfix_str(f"{speed.overall():,.0f} run-steps/s", refresh=False)
                bar.update(learner.log.progress(step) - bar.n)
        bar.update(learner.log.progress(learner.env_steps) - bar.n)
    if checkpoint is not None:
        save_checkpoint(learner, checkpoint)
    learner.collector.shutdown()
    return _cell_results(learner, hooks_of, loggers)


def _start(pack: Pack, checkpoint: Path | None, resume: bool) -> Learner:
    """The pack's learner, built afresh, or resumed from ``checkpoint``."""
    if pack.base.train.compile:
        # Each training compiles afresh. Dynamo's caches outlive a training, and a process
        # that trains many cells one after another (a study's worker) would reach its
        # recompile limit (8 an env function) after a few env configs and train the later
        # cells eagerly: a cell's numbers would depend on the cells before it in the process.
        torch.compiler.reset()
    if not resume:
        return build_learner(pack)
    if checkpoint is None:
        raise ValueError("resume needs a checkpoint path")
    learner = build_learner(pack, checkpoint_runs(checkpoint))  # the runs it still steps
    load_checkpoint(learner, checkpoint)
    return learner


def _evaluate_cells(
    learner: Learner,
    slices: list[slice],
    hooks_of: list[list[EvalHook]],
    loggers: list,
    next_eval: list[int],
    step: int,
) -> None:
    """After env step ``step``: note the cells whose runs have all finished, and run a cell's
    hooks when its slowest run has done its next ``train.eval_every`` episodes (``next_eval``,
    advanced in place)."""
    pack, log, tc = learner.pack, learner.log, learner.pack.base.train
    for c, sl in enumerate(slices):
        if learner.finished_at[c] is None and log.finished[sl].all():
            learner.finished_at[c] = step  # where the cell's training ends, alone
        done = int(log.count[sl].min())
        if hooks_of[c] and tc.eval_every and done >= next_eval[c]:
            if not log.finished[sl].all():  # at the end the final hook runs instead
                nets = learner.deployed(_cell_nets(learner.current(), pack, c))
                ctx = HookContext(pack.cells[c], nets, step, done, False, loggers[c])
                values = run_hooks(hooks_of[c], ctx)
                learner.evaluations[c].append({"env_steps": step, **values})
            next_eval[c] += tc.eval_every


def _cell_results(
    learner: Learner, hooks_of: list[list[EvalHook]], loggers: list
) -> list[TrainResult]:
    """Each cell's result at the end of training: its final networks, its final hooks, its
    greedy test and its share of the episode log."""
    pack, log = learner.pack, learner.log
    results = []
    for c, (cell, sl) in enumerate(zip(pack.cells, pack.slices(), strict=True)):
        final = learner.deployed(_cell_nets(learner.final, pack, c))
        history, steps = learner.evaluations[c], learner.finished_at[c]
        if hooks_of[c]:
            reached = int(log.count[sl].clamp(max=log.budget).min())
            ctx = HookContext(cell, final, steps, reached, True, loggers[c])
            values = run_hooks(hooks_of[c], ctx)
            history.append({"env_steps": steps, **values})
        greedy = greedy_test_of(cell, final, cell.seed, cell.train.device)
        episodes = log if len(pack.cells) == 1 else log.of_runs(sl)
        results.append(TrainResult(final, episodes, greedy, steps, history))
    return results


def _cell_nets(net: BatchedDuelingQNet, pack: Pack, cell: int) -> BatchedDuelingQNet:
    """The networks of one cell's runs: ``net`` itself when the pack has one cell, else a
    copy of its rows."""
    if len(pack.cells) == 1:
        return net
    sl = pack.slices()[cell]
    agents = net.n_agents
    rows = torch.arange(sl.start * agents, sl.stop * agents, device=net.weights[0].device)
    return net.select(rows.reshape(-1, agents))


def iteration(
    learner: Learner,
    collected: Collected,
    batch_size: int,
    clock: Callable[[str], None] | None = None,
):
    """The next env step of every run, of the collector batch ``collected``
    (:func:`step_learner` collects it): store it (a batch's every step at its first), record
    episodes (the final networks of the runs that end their training here kept), update, copy
    targets. ε anneals in the exploration module as the collector calls it.

    The schedule (SPEC §1; ``train.learning_starts``, ``learn_every``, ``target_update_unit``
    of the learner's config): env step ``t`` (1-based, ``learner.env_steps`` after the call)
    anneals ε iff ``t > learning_starts``, and is followed by one update of every network iff
    also ``t % learn_every == 0`` and the memories hold a mini-batch of ``batch_size``; the
    target updater steps once per env step, or once after each update.

    Returns ``(env steps so far, the mini-batch's storage indices ``(rows, cols)`` (see
    :meth:`~sosrl.trainers.replay.PerNetworkReplayBuffer.draw`) or None, per-network losses or
    None)``.
    ``clock``, when given, is called with each phase's name as the phase ends (``"store"``,
    ``"bookkeeping"``, ``"draw"``, ``"update"``, ``"target"``; no draw or update at a step
    not followed by an update): how ``sosrl bench --breakdown`` times a step's phases.
    """
    mark = clock or _no_clock
    tc = learner.pack.base.train
    learner.env_steps += 1
    step = learner.env_steps
    t = collected.applied
    collected.applied += 1
    if t == 0:  # the batch's every step, in their order: one write
        learner.buffer.add_step(collected.batch)
    mark("store")
    runs = None if learner.stepping_all else learner.runs
    just_done = learner.log.record_step(collected.columns, t, runs) | learner.log.stop(step)
    if just_done.any():
        snapshot(learner.final, learner.net, just_done, learner.runs)
    mark("bookkeeping")
    drawn = losses = None
    per_update = tc.target_update_unit == "update"
    if will_update(step, tc, learner.buffer.filled, batch_size):
        drawn = learner.buffer.draw()
        mark("draw")
        losses = learner.update(learner.buffer.stored, *drawn)
        mark("update")
        if per_update:
            learner.target.step()  # copies after every target_update-th update
    if not per_update:
        learner.target.step()  # copies every target_update env steps
    mark("target")
    return step, drawn, losses


def will_update(step, tc: TrainConfig, filled, batch_size: int | None = None):
    """Whether env step ``step`` (1-based) is followed by an update (SPEC §1): past
    ``train.learning_starts``, a multiple of ``train.learn_every``, with ``filled``
    transitions a memory (at least a mini-batch of ``batch_size``, default
    ``train.batch_size``). Ints give a bool; tensors of steps and fills, a tensor of them
    (how ``sosrl study --estimate`` counts a training's updates)."""
    batch = tc.batch_size if batch_size is None else batch_size
    return (step > tc.learning_starts) & (step % tc.learn_every == 0) & (filled >= batch)


def updates_between(first: int, last: int, tc: TrainConfig) -> int:
    """How many of the env steps ``first + 1 … last`` of a training are followed by an update
    (:func:`will_update`, one transition a memory per env step)."""
    t = torch.arange(first + 1, last + 1)
    return int(will_update(t, tc, t.clamp(max=tc.buffer_size)).sum())


def step_learner(learner: Learner, clock: Callable[[str], None] | None = None):
    """Apply the next env step of every run (:func:`iteration`, with the learner's own
    mini-batch size), collecting the next batch first when the last one is all applied: the
    one way to drive a learner by hand, a step at a time (benches, the estimate's calibration,
    tests). With ``clock``, the collection is phase ``"collector"`` (timed from the caller's
    start of the step; nothing at a step whose batch was collected before), then
    :func:`iteration`'s. Returns what :func:`iteration` returns."""
    tc = learner.pack.base.train
    if whole(learner.pending):
        if learner.batches is None:
            learner.batches = iter(learner.collector)
        # SPEC §1: ε anneals after every env step t > learning_starts. The collector calls the
        # policy once an env step, so the call for step t is the module's call number
        # calls + (t − env_steps) of those to come (its count includes calls made before the
        # training, e.g. the collector's probe of the policy when it is built).
        explore = learner.explore
        explore.anneal_after = tc.learning_starts - learner.env_steps + explore.calls
        batch = next(learner.batches)
        learner.pending = Collected(batch, learner.log.columns(batch))
    if clock is not None:
        clock("collector")
    return iteration(learner, learner.pending, tc.batch_size, clock)


def _no_clock(phase: str) -> None:
    pass
