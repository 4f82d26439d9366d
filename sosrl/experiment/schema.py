"""The config of a training: :class:`ExperimentConfig` (task, team, seed, env) around
:class:`TrainConfig`, the hyper-parameters of the learners (SPEC §1: independent deep
Q-learning, and VDN, QMIX and shared networks beside it).

``TrainConfig``'s defaults are box-pushing's; a config of another task takes that task's paper
values where they differ (``Task.train_defaults`` in :mod:`sosrl.envs.registry`, applied by
:func:`sosrl.experiment.build`, which also reads presets, YAML files and overrides).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Literal

from sosrl.config import check, check_device
from sosrl.envs.registry import TASKS
from sosrl.experiment.learners import learner_traits, offering


@dataclass(frozen=True)
class TrainConfig:
    """How a team is trained: R independent runs, each with N agents, by one of the learners
    of SPEC §1 (independent Q-learning by default).

    Sizes of the networks' inputs and outputs are read from the env's specs, not set here.
    """

    runs: int = 100
    """R, independent runs (seeds) trained together, one world each."""
    learner: str = "iql"
    """How a run's agents learn (SPEC §1 "Learners"), one of
    :data:`~sosrl.experiment.learners.LEARNERS`: ``iql``, a network, target and memory of its
    own per agent, each trained on its own TD error (the paper's); ``vdn``, the same networks
    trained on one TD error of the team value Σ_i Q_i; ``qmix``, the team value mixed by a
    monotonic network of the state (``mixing_embed``); ``shared``, one network per run used by
    all its agents and trained on all their transitions (``agent_ids``). Every run keeps its
    own networks and mixer; trained agents act on their own networks alone."""
    mixing_embed: int = 32
    """``qmix``: the width of the mixing network and of its hyper-networks (SPEC §1)."""
    agent_ids: int = 0
    """``shared``: one-hot agent-index inputs appended to every observation, padded to this
    team size (0: none, and every agent of a run acts alike on the same observation). A team
    of up to ``agent_ids`` agents can then be tested; agent ``m`` of any team gets index ``m``."""
    episodes: int = 16_000
    """Training episodes per run; a run's final networks are those at the end of its last one."""
    env_steps: int = 0
    """An env-step budget per run as well (0: none): training ends at ``env_steps`` env steps
    or at ``episodes`` episodes, whichever comes first, and a run stopped by the step budget
    keeps its networks as of that step (its open episode is not recorded). Counted in env
    steps whatever ``step_unit`` is — each env step is one gradient step of every network (or
    each ``learn_every``-th after ``learning_starts``) — so that teams whose episodes differ in
    length get the same updates."""
    hidden: tuple[int, ...] = (16,)
    """Hidden layer widths of each agent's dueling Q-network."""
    buffer_size: int = 1_000
    """Replay memory per agent (FIFO), in transitions."""
    batch_size: int = 32
    """Mini-batch per agent and gradient step."""
    gamma: float = 0.99
    lr: float = 1e-3
    """Adam learning rate."""
    eps_init: float = 1.0
    eps_end: float = 0.005
    eps_steps: int = 100_000
    """Env steps (of ``step_unit``) over which ε falls linearly from eps_init to eps_end, from
    the end of the warm-up (``learning_starts``) on."""
    target_update: int = 200
    """Steps between hard copies of each network into its target: env steps (of
    ``step_unit``), or gradient updates with ``target_update_unit: update``."""
    target_update_unit: Literal["env", "update"] = "env"
    """What ``target_update`` counts (SPEC §1): ``env`` steps (of ``step_unit``, converted to
    env steps as ``eps_steps`` is), or gradient ``update``s — the authors' implementation copies
    every 200 learning steps. With ``update``, the targets are copied after every
    ``target_update``-th update, that is before update ``target_update + 1``, ``2·target_update
    + 1``, …: the authors' copy before every ``target_update``-th update counted from the first
    (whose first copy, before anything is learned, changes nothing). A count of updates is not
    converted by ``step_unit``."""
    learning_starts: int = 0
    """Env steps of warm-up (SPEC §1, the authors' implementation: 2,000): no gradient update
    and no annealing of ε during them, so the agents act with ``eps_init`` (uniform random
    actions at 1.0) while their memories fill. Env step ``t`` (1-based, ``Learner.env_steps``)
    is followed by an update iff ``t > learning_starts``, ``t % learn_every == 0`` and the
    memories hold a mini-batch; ε anneals by one step after each env step ``t >
    learning_starts``, so the ε of env step ``t`` is that of step ``t − learning_starts`` of a
    training without warm-up. The authors count env steps from 0 (their step ``s`` is our
    ``t − 1``), so with the same condition their first update comes one env step later than
    ours: a one-step offset. Counted in env steps whatever ``step_unit`` is."""
    learn_every: int = 1
    """One gradient update of every network after every ``learn_every``-th env step (SPEC §1:
    1, the paper's; the authors' implementation: 5), counted from step 1 (see
    ``learning_starts``). Counted in env steps whatever ``step_unit`` is."""
    init: Literal["torch", "tf1"] = "torch"
    """The networks' initial weights, drawn from each run's own seed: ``torch``, as
    ``torch.nn.Linear`` (uniform in ``±1/sqrt(fan_in)``, weights and biases); or ``tf1``, the
    authors' implementation's TensorFlow 1 initialisers: every weight from Normal(0, 0.3) (not
    truncated) and every bias 0.1, the hidden layers' and both dueling heads' (V and A)
    (:data:`~sosrl.modules.dueling.TF1_WEIGHT_STD`, :data:`~sosrl.modules.dueling.TF1_BIAS`)."""
    step_unit: Literal["env", "agent"] = "env"
    """What ``eps_steps``, ``target_update`` and the env's ``max_steps`` count (SPEC §1, the
    paper's ambiguous "training step"): ``env`` steps (one decision of every agent), or
    ``agent`` decisions — "each time an agent chooses its action" — N of them per env step, so
    that a team of N ends an episode after ``ceil(max_steps / N)`` env steps and anneals ε and
    copies its targets N times as often per env step."""
    greedy_max_steps: int = 0
    """The step limit of the greedy test at the end of training and in the greedy-score hook
    (0: the training episodes' own, ``env.max_steps`` as ``step_unit`` counts it). In env steps
    of the test episode whatever ``step_unit`` is; it may be shorter or longer than the
    training's limit. The authors' implementation stops its greedy test after 200 steps
    (``steps > 200``: 201 env steps) while its training episodes run to 501."""
    loss: Literal["l2", "smooth_l1"] = "l2"
    """Squared TD error (the paper's) or Huber."""
    double_dqn: bool = False
    compile: bool = False
    """``torch.compile`` the loss and backward pass (faster updates after a one-off compile of
    some seconds; needs a C++ compiler on a CPU)."""
    device: str = "cpu"
    log_every: int = 500
    """Env steps between TensorBoard scalars."""
    log_per_run: bool = True
    """Also log each run's episode return and reward terms (``runs/return/<run>``,
    ``runs/reward_<term>/<run>``), not only their mean ± SEM over runs."""
    eval_every: int = 0
    """Episodes (of the slowest run) between evaluation hooks; 0 turns them off (the default)."""
    eval_team_sizes: tuple[int, ...] = ()
    """Test team sizes of the stock transfer hook (none: greedy score only)."""
    eval_noise: float = 0.1
    eval_sets: int = 10
    eval_episodes: int = 20
    eval_video: bool = False
    """At each evaluation hook, the greedy episode of the run of the best greedy score now as a
    TensorBoard video (``eval/greedy_episode``) in the run directory's log
    (:class:`sosrl.viewing.video.VideoHook`); needs moviepy < 2 (the ``video`` extra)."""
    checkpoint_every: int = 10_000
    """Env steps between checkpoints (0: only at the end)."""
    drop_finished: float = 0.5
    """Stop stepping the runs that have played their episodes once no more than this share of
    the runs stepped is still training (0: step every run to the end): the unfinished go on
    in a learner of their own (:mod:`sosrl.trainers.compact`), exactly as they would have, and a
    finished run costs nothing more. Changes no eager result (a compiled one to float rounding);
    at most a few rebuilds (and, with ``compile``, compilations) a training, looked for every
    5,000 env steps."""
    out_dir: str = "runs"
    """Folder in which each training gets its own run directory."""
    name: str = ""
    """Run directory name; default ``<task>-N<n_agents>-s<seed>-<date>-<time>``."""

    def _at_least(self, minimum: int, fields: tuple[str, ...], p: str) -> None:
        for field in fields:
            value = getattr(self, field)
            check(value >= minimum, f"{p}{field}", value, f"must be an integer >= {minimum}")

    def validate(self, prefix: str = "") -> None:
        p = f"{prefix}." if prefix else ""
        counts = ("runs", "episodes", "buffer_size", "batch_size", "eps_steps", "target_update")
        self._at_least(1, (*counts, "learn_every", "log_every"), p)
        check(
            len(self.hidden) >= 1 and min(self.hidden) >= 1,
            f"{p}hidden",
            self.hidden,
            "must list at least one width >= 1",
        )
        check(
            self.batch_size <= self.buffer_size,
            f"{p}batch_size",
            self.batch_size,
            f"must not exceed buffer_size ({self.buffer_size})",
        )
        learner = learner_traits(self.learner, f"{p}learner")
        self._at_least(1, ("mixing_embed",), p)
        self._at_least(0, ("agent_ids",), p)
        check(
            self.agent_ids == 0 or learner.agent_ids,
            f"{p}agent_ids",
            self.agent_ids,
            "tells the agents of one shared network apart: needs train.learner: "
            f"{' or '.join(offering('agent_ids'))} (not {self.learner})",
        )
        check(
            not self.double_dqn or learner.double_dqn,
            f"{p}double_dqn",
            self.double_dqn,
            f"is not offered with train.learner: {self.learner} (its team target takes each "
            "agent's max)",
        )
        check(
            self.agent_ids == 0 or all(n <= self.agent_ids for n in self.eval_team_sizes),
            f"{p}eval_team_sizes",
            self.eval_team_sizes,
            f"agent-index inputs are padded to train.agent_ids = {self.agent_ids} agents: no "
            "larger test team",
        )
        check(0.0 <= self.gamma <= 1.0, f"{p}gamma", self.gamma, "must lie in [0, 1]")
        check(self.lr > 0, f"{p}lr", self.lr, "must be positive")
        for field in ("eps_init", "eps_end"):
            value = getattr(self, field)
            check(0.0 <= value <= 1.0, f"{p}{field}", value, "must lie in [0, 1]")
        # SPEC §1: ε falls (or stays); TorchRL's annealing refuses a rising one at build time.
        check(
            self.eps_end <= self.eps_init,
            f"{p}eps_end",
            self.eps_end,
            f"must not exceed eps_init ({self.eps_init}): ε anneals downwards",
        )
        check_device(self.device, f"{p}device")
        zero_or_more = ("env_steps", "learning_starts", "greedy_max_steps", "checkpoint_every")
        self._at_least(0, (*zero_or_more, "eval_every"), p)
        # The evaluation hooks' settings fail here, not at their first call hours into training.
        self._at_least(1, ("eval_sets", "eval_episodes"), p)
        noise = self.eval_noise
        check(0.0 <= noise <= 1.0, f"{p}eval_noise", noise, "must lie in [0, 1]")
        check(
            all(n >= 1 for n in self.eval_team_sizes),
            f"{p}eval_team_sizes",
            self.eval_team_sizes,
            "team sizes must be integers >= 1",
        )
        check(
            not self.eval_video or self.eval_every >= 1,
            f"{p}eval_video",
            self.eval_video,
            "films the evaluation hooks: set train.eval_every too",
        )
        check(
            0.0 <= self.drop_finished < 1.0,
            f"{p}drop_finished",
            self.drop_finished,
            "must lie in [0, 1): the share of the runs stepped still training (0: never drop)",
        )
        check("/" not in self.name, f"{p}name", self.name, "must be a plain folder name")


@dataclass(frozen=True)
class ExperimentConfig:
    """What to run: the task, the team, how to train it, and the env parameters.

    ``env`` holds the task's own config dataclass (e.g.
    :class:`~sosrl.envs.box_pushing.BoxPushingConfig`); :func:`sosrl.experiment.build` picks
    it by ``task``.
    """

    task: str = "box_pushing"
    n_agents: int = 5
    """Team size N."""
    seed: int = 0
    train: TrainConfig = dataclasses.field(default_factory=TrainConfig)
    env: Any = None

    def validate(self, prefix: str = "") -> None:
        p = f"{prefix}." if prefix else ""
        check(self.task in TASKS, f"{p}task", self.task, f"must be one of {sorted(TASKS)}")
        check(self.n_agents >= 1, f"{p}n_agents", self.n_agents, "must be an integer >= 1")
        check(self.seed >= 0, f"{p}seed", self.seed, "must be an integer >= 0")


def check_learner(cfg: ExperimentConfig, has_state: bool) -> None:
    """What the learner needs of the team and the task (SPEC §1 "Learners"), refused by name:
    ``qmix`` a global state for its mixer (``has_state``: the task's), ``shared`` with
    agent-index inputs a team no larger than ``train.agent_ids``."""
    tc = cfg.train
    check(
        not learner_traits(tc.learner).needs_state or has_state,
        "train.learner",
        tc.learner,
        f"mixes the agents' values by a state, and the task {cfg.task!r} offers none",
    )
    check(
        tc.agent_ids == 0 or cfg.n_agents <= tc.agent_ids,
        "n_agents",
        cfg.n_agents,
        f"exceeds train.agent_ids = {tc.agent_ids}, the team size agent-index inputs are padded to",
    )


def in_env_steps(count: int, cfg: ExperimentConfig, n_agents: int | None = None) -> int:
    """``count`` (of ``train.step_unit``) in env steps for a team of ``n_agents`` (default the
    config's): itself for ``env``; ``ceil(count / N)`` for ``agent`` (at least 1)."""
    if cfg.train.step_unit == "env":
        return count
    n = cfg.n_agents if n_agents is None else n_agents
    return max(1, -(-count // n))


def episode_env(cfg: ExperimentConfig, n_agents: int | None = None) -> Any:
    """The env config a team of ``n_agents`` (default the config's) plays under: ``cfg.env``
    with its time limit in env steps (:func:`in_env_steps`)."""
    if cfg.train.step_unit == "env":
        return cfg.env
    return dataclasses.replace(cfg.env, max_steps=in_env_steps(cfg.env.max_steps, cfg, n_agents))


def greedy_env(cfg: ExperimentConfig) -> Any:
    """The env config of the greedy test of ``cfg``'s team: :func:`episode_env`, its time limit
    set to ``train.greedy_max_steps`` env steps where that is not 0 (SPEC §1, the authors'
    shorter greedy test), so that the env truncates the test episode there."""
    env_cfg = episode_env(cfg)
    cap = cfg.train.greedy_max_steps
    return dataclasses.replace(env_cfg, max_steps=cap) if cap else env_cfg


def unplaced(cfg: ExperimentConfig) -> ExperimentConfig:
    """``cfg`` without where its run lies (``train.out_dir`` and ``train.name`` blanked): two
    configs equal under this train the same networks, wherever their run directories are (a
    study reached by another spelling of ``--out``, or moved; the cells of a pack)."""
    return dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, out_dir="", name=""))
