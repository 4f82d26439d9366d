"""The learners of SPEC §1 "Learners" (``train.learner``): one entry each, saying what it trains
and what it allows.

This is the one list of learners. The config's validation reads what each allows from here
(:meth:`TrainConfig.validate <sosrl.experiment.schema.TrainConfig.validate>`,
:func:`~sosrl.experiment.schema.check_learner`), and the trainer builds each from its entry in
:mod:`sosrl.trainers.learners`, whose specs are keyed by these names. Adding a learner is an
entry here, its spec there, its modules and its docs (docs/development.md, "Adding a learner").
"""

from __future__ import annotations

from dataclasses import dataclass

from sosrl.config import ConfigError


@dataclass(frozen=True)
class LearnerTraits:
    """What a learner trains, in the terms the config and the trainer both need."""

    name: str
    summary: str
    """One line for ``--help`` and docs."""
    team_target: bool
    """One TD error per run, of a team value mixed from the agents' values (value
    decomposition): a run's agents learn from the same env steps (one mini-batch of joint
    transitions), and the loss is kept per run."""
    shared_network: bool
    """One network per run, used by all its agents and trained on all their transitions; it may
    tell its agents apart by one-hot index inputs (``train.agent_ids``)."""
    needs_state: bool = False
    """Its mixer reads a global state: the task must offer one (``Task.state``)."""

    @property
    def same_rows(self) -> bool:
        """Whether a run's N memories are read at the same rows (its joint transitions)."""
        return self.team_target

    @property
    def double_dqn(self) -> bool:
        """Whether ``train.double_dqn`` is offered: not with a team target, which takes each
        agent's own max."""
        return not self.team_target

    @property
    def agent_ids(self) -> bool:
        """Whether ``train.agent_ids`` (one-hot agent-index inputs) is offered."""
        return self.shared_network


LEARNERS: dict[str, LearnerTraits] = {
    t.name: t
    for t in (
        LearnerTraits(
            "iql",
            "a network, target and memory per agent, each on its own TD error (the paper's)",
            team_target=False,
            shared_network=False,
        ),
        LearnerTraits(
            "vdn",
            "the agents' networks on one TD error of the team value, their sum",
            team_target=True,
            shared_network=False,
        ),
        LearnerTraits(
            "qmix",
            "the agents' networks on one TD error of the team value, mixed monotonically by "
            "a network of the state",
            team_target=True,
            shared_network=False,
            needs_state=True,
        ),
        LearnerTraits(
            "shared",
            "one network per run, used by all its agents, on all their TD errors",
            team_target=False,
            shared_network=True,
        ),
    )
}
"""Every learner, by ``train.learner`` name, in the order docs and benches list them."""


def learner_traits(name: str, field: str = "train.learner") -> LearnerTraits:
    """The entry of learner ``name``; an unknown name is refused naming ``field``."""
    if name not in LEARNERS:
        raise ConfigError(field, name, f"must be one of {tuple(LEARNERS)}")
    return LEARNERS[name]


def offering(capability: str) -> tuple[str, ...]:
    """The learners whose ``capability`` (a :class:`LearnerTraits` property) holds."""
    return tuple(n for n, t in LEARNERS.items() if getattr(t, capability))
