"""Bad inputs: every one is refused the same way, before any work.

The contract (one case per line of :data:`CASES`): a bad config value, command-line argument or
file handed to ``sosrl`` gives exit status 2 and ONE line on stderr, ``sosrl <command>: error:
...``, naming the dotted config key (``train.eps_end``), the option (``--out``) or the file's
path; no traceback; and not one file of any run or study directory involved is created,
removed or changed (every file under the test's folder is hashed before and after). Errors of
argparse itself (an unknown option, a value of the wrong type for ``type=int``) exit through
``SystemExit(2)`` with argparse's usage line first.

``sosrl doctor`` has a contract of its own (:func:`test_doctor_names_each_broken_file`): it exits
1 and names the broken file in its report; 2 only for a directory that is none of sosrl's.

Each case works on its own copy of a tiny finished run and a tiny finished study, made once per
module. Work that must not start for a refused input (a training, an evaluation, a study, a
benchmark, a picture) is replaced by a guard that fails the case, so that an input let through
shows as such, quickly.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import shlex
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import torch
import yaml
from helpers import EASY_STUDY_LAYOUT

import sosrl.cli.bench
import sosrl.cli.evaluate
import sosrl.cli.render
import sosrl.cli.study
import sosrl.cli.train
import sosrl.studies.report
from sosrl.cli import main

TINY_STUDY = {
    "name": "tiny",
    "base": "box_pushing",
    "grid": {"n_agents": [2]},
    "overrides": {
        **EASY_STUDY_LAYOUT,
        "train.eps_steps": 200,
        "train.runs": 2,
        "train.episodes": 3,
    },
    "eval": {"noise": [0.1], "team_sizes": [2], "sets": 2, "episodes": 2},
}
"""One cell of two runs of three episodes: trained and evaluated in a few seconds."""
CELL = "n_agents=2"


# --------------------------------------------------------------------------------------------
# The finished run and study every case copies
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory) -> Path:
    """A finished training of 2 runs of 4 episodes: ``<tmp>/runs/ok``."""
    torch.set_num_threads(1)
    runs = tmp_path_factory.mktemp("finished_run") / "runs"
    argv = ["train", "--no-progress", "train.runs=2", "train.episodes=4"]
    assert main([*argv, f"train.out_dir={runs}", "train.name=ok"]) == 0
    return runs / "ok"


@pytest.fixture(scope="module")
def finished_study(tmp_path_factory) -> tuple[Path, Path]:
    """A finished study of one cell: its YAML and its study directory."""
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("finished_study")
    study_yaml = root / "study.yaml"
    study_yaml.write_text(yaml.safe_dump(TINY_STUDY, sort_keys=False))
    out = root / "studies"
    assert main(["study", str(study_yaml), "--out", str(out), "--no-progress"]) == 0
    return study_yaml, out / "tiny-quick"


class WorkStarted(Exception):
    """Raised by a guard: the command went on to its work with an input it should refuse."""


@dataclasses.dataclass
class World:
    """A test's own folder: copies of the finished run and study, and a few ordinary files."""

    root: Path

    @property
    def places(self) -> dict[str, Path]:
        r = self.root
        return {
            "{tmp}": r,
            "{runs}": r / "runs",
            "{run}": r / "runs" / "ok",
            "{studies}": r / "studies",
            "{study}": r / "studies" / "tiny-quick",
            "{cell}": r / "studies" / "tiny-quick" / "cells" / CELL,
            "{study_yaml}": r / "study.yaml",
            "{sy}": r / "s.yaml",  # a study YAML a case writes
            "{cfg}": r / "cfg.yaml",  # a config YAML a case writes
            "{file}": r / "file.txt",
            "{empty}": r / "empty",
            "{taken_png}": r / "taken.png",
            "{taken_json}": r / "taken.json",
        }

    def expand(self, text: str) -> str:
        for key, path in self.places.items():
            text = text.replace(key, str(path))
        return text

    def path(self, text: str) -> Path:
        return Path(self.expand(text))


@pytest.fixture
def world(tmp_path, finished_run, finished_study, monkeypatch) -> World:
    study_yaml, study_dir = finished_study
    w = World(tmp_path)
    shutil.copytree(finished_run, w.path("{run}"))
    shutil.copytree(study_dir, w.path("{study}"))
    shutil.copyfile(study_yaml, w.path("{study_yaml}"))
    w.path("{file}").write_text("an ordinary file, not a folder\n")
    w.path("{empty}").mkdir()
    w.path("{taken_png}").write_bytes(b"not really a picture\n")
    w.path("{taken_json}").write_text('{"mine": true}\n')
    monkeypatch.chdir(tmp_path)  # defaults (runs/, studies/) land in the hashed folder too
    _guard_work(monkeypatch)
    return w


def _guard_work(monkeypatch) -> None:
    def refuse(what: str):
        def guard(*args, **kwargs):
            raise WorkStarted(f"{what} started: the input was not refused before the work")

        return guard

    real_train_runs = sosrl.cli.train.train_runs

    def train_runs(runs, pack_dir, *, resume, progress):
        if not resume:  # a resume checks its checkpoint inside train_runs
            raise WorkStarted("a new training started: the input was not refused before it")
        return real_train_runs(runs, pack_dir, resume=resume, progress=progress)

    monkeypatch.setattr(sosrl.cli.train, "train_runs", train_runs)
    monkeypatch.setattr(sosrl.cli.evaluate, "evaluate_run", refuse("the evaluation"))
    monkeypatch.setattr(sosrl.cli.study, "run_study", refuse("the study"))
    monkeypatch.setattr(sosrl.cli.bench, "_env_part", refuse("the env benchmark"))
    monkeypatch.setattr(sosrl.cli.bench, "_train_part", refuse("the training benchmark"))
    monkeypatch.setattr(sosrl.cli.render, "make_env", refuse("the rendering"))
    monkeypatch.setattr(sosrl.studies.report, "_save_figures", refuse("the report's figures"))


def snapshot(root: Path) -> dict[str, str]:
    """Every file under ``root`` (hidden ones included): its relative path and sha256."""
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file() or p.is_symlink()
    }


def changes(before: dict[str, str], after: dict[str, str]) -> str:
    created = sorted(after.keys() - before.keys())
    removed = sorted(before.keys() - after.keys())
    changed = sorted(k for k in before.keys() & after.keys() if before[k] != after[k])
    found = (("created", created), ("removed", removed), ("changed", changed))
    parts = [f"{what} {names}" for what, names in found if names]
    return "; ".join(parts)


# --------------------------------------------------------------------------------------------
# What a case does to its copy before the command runs
# --------------------------------------------------------------------------------------------

Setup = Callable[[World], None]


def write(where: str, content: str | bytes) -> Setup:
    """Write ``content`` (placeholders expanded in text) to ``where``."""

    def step(w: World) -> None:
        path = w.path(where)
        path.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(w.expand(content))

    return step


def truncate(where: str) -> Setup:
    def step(w: World) -> None:
        path = w.path(where)
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])

    return step


GARBAGE = bytes(range(256)) * 8


def garbage(where: str) -> Setup:
    return write(where, GARBAGE)


def remove(where: str) -> Setup:
    def step(w: World) -> None:
        w.path(where).unlink()

    return step


def torch_edit(where: str, edit: Callable[[Any], Any]) -> Setup:
    """Load a torch file (weights only), change it with ``edit`` (which may return a whole new
    payload), save it back."""

    def step(w: World) -> None:
        path = w.path(where)
        payload = torch.load(path, weights_only=True)
        new = edit(payload)
        torch.save(payload if new is None else new, path)

    return step


def torch_drop(where: str, key: str) -> Setup:
    def edit(payload: dict) -> None:
        del payload[key]

    return torch_edit(where, edit)


def json_edit(where: str, edit: Callable[[Any], Any]) -> Setup:
    def step(w: World) -> None:
        path = w.path(where)
        data = json.loads(path.read_text())
        new = edit(data)
        path.write_text(json.dumps(data if new is None else new))

    return step


def yaml_set(where: str, dotted: str, value: Any) -> Setup:
    """Set the dotted key of a YAML file's mapping to ``value``."""

    def step(w: World) -> None:
        path = w.path(where)
        data = yaml.safe_load(path.read_text())
        *parents, last = dotted.split(".")
        node = data
        for part in parents:
            node = node[part]
        node[last] = value
        path.write_text(yaml.safe_dump(data, sort_keys=False))

    return step


def study(**changes: Any) -> Setup:
    """Write ``{sy}``: the tiny study with top-level keys changed (None: removed)."""
    data = {**TINY_STUDY, **changes}
    data = {k: v for k, v in data.items() if v is not None}
    return write("{sy}", yaml.safe_dump(data, sort_keys=False))


def _set(key: str, value: Any) -> Callable[[dict], None]:
    def edit(data: dict) -> None:
        data[key] = value

    return edit


def _set_greedy(key: str, value: Any) -> Callable[[dict], None]:
    def edit(data: dict) -> None:
        data["greedy"][key] = value

    return edit


def _wrong_shape(key: str) -> Callable[[dict], None]:
    """Replace the first tensor of ``payload[key]`` (a list or a state dict) by one of
    another shape."""

    def edit(payload: dict) -> None:
        part = payload[key]
        if isinstance(part, list):
            part[0] = torch.zeros(*part[0].shape[:-1], part[0].shape[-1] + 1)
        else:
            name = next(k for k, v in part.items() if isinstance(v, torch.Tensor) and v.ndim)
            part[name] = torch.zeros(*part[name].shape[:-1], part[name].shape[-1] + 1)

    return edit


# --------------------------------------------------------------------------------------------
# The cases
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Case:
    id: str
    argv: tuple[str, ...]
    names: tuple[str, ...]
    """What the message must hold (placeholders expanded): the field, the option or the path."""
    setup: tuple[Setup, ...] = ()
    argparse: bool = False
    """An error of argparse's own: ``SystemExit(2)``, its usage line, then the message."""


def C(id: str, argv: str, *names: str, setup=(), argparse=False) -> Case:
    return Case(id, tuple(shlex.split(argv)), names, tuple(setup), argparse)


def T(id: str, overrides: str, *names: str, setup=()) -> Case:
    """A new training (source, if any, then overrides) into ``{runs}``, beside the run
    ``ok``: a run directory made there is a change the hashes see."""
    return C(id, f"train --no-progress {overrides} train.out_dir={{runs}}", *names, setup=setup)


def RESUME(id: str, *names: str, setup=(), extra: str = "") -> Case:
    """``sosrl train --resume`` of the copied run, its summary removed first (a finished run's
    resume has nothing to do and does not read the checkpoint)."""
    steps = (remove("{run}/summary.json"), *setup)
    return C(id, f"train --no-progress --resume {{run}} {extra}", *names, setup=steps)


def EVAL(id: str, options: str, *names: str, setup=(), argparse=False) -> Case:
    return C(id, f"eval {{run}} --no-progress {options}", *names, setup=setup, argparse=argparse)


def REPORT(id: str, *names: str, setup=()) -> Case:
    return C(id, "report {study}", *names, setup=setup)


def STUDY(id: str, options: str, *names: str, setup=(), source="{sy}", argparse=False) -> Case:
    """``sosrl study`` of ``{sy}`` (written by ``setup``: by default the tiny study itself) into
    ``{studies}``, which holds the finished tiny study."""
    setup = setup or (study(),)
    argv = f"study {source} --out {{studies}} --no-progress {options}"
    return C(id, argv, *names, setup=setup, argparse=argparse)


def BENCH(id: str, options: str, *names: str, setup=(), argparse=False) -> Case:
    argv = f"bench --quick --only env --envs 1 {options}"
    return C(id, argv, *names, setup=setup, argparse=argparse)


def RENDER(id: str, options: str, *names: str, setup=(), argparse=False) -> Case:
    return C(id, f"render --frame {options}", *names, setup=setup, argparse=argparse)


REFERENCE = "window_start,window_end,seed1\n0,2,0.5\n"


def COMPARE(id: str, options: str, *names: str, setup=(), run="{run}", argparse=False) -> Case:
    """``sosrl compare`` of ``run`` against a good reference table ``{tmp}/ref.csv`` into a new
    ``{tmp}/cmp`` (what ``options`` and ``setup`` do not change)."""
    argv = f"compare {run} --reference {{tmp}}/ref.csv --out {{tmp}}/cmp {options}"
    return C(id, argv, *names, setup=[write("{tmp}/ref.csv", REFERENCE), *setup], argparse=argparse)


PWNED = "{tmp}/PWNED"
"""What a YAML tag that runs a command would create (the hashes would see it)."""
RUN_TAG = f'!!python/object/apply:os.system ["touch {PWNED}"]'

CONFIG_VALUES = [
    # wrong types
    T("type-lr-string", "train.lr=abc", "train.lr"),
    T("type-runs-float", "train.runs=2.5", "train.runs"),
    T("type-double-dqn", "train.double_dqn=maybe", "train.double_dqn"),
    T("type-compile", "train.compile=1", "train.compile"),
    T("type-n-agents-string", "n_agents=three", "n_agents"),
    T("type-hidden-scalar", "train.hidden=16", "train.hidden"),
    T("type-hidden-strings", "train.hidden=[a,b]", "train.hidden"),
    T("type-world-size-short", "env.world_size=[600]", "env.world_size"),
    T("type-device-number", "train.device=3", "train.device"),
    T("type-lr-infinite", "train.lr=.inf", "train.lr"),
    T("type-env-mapping", "env=3", "env"),
    # out of range
    T("range-runs-0", "train.runs=0", "train.runs"),
    T("range-episodes-0", "train.episodes=0", "train.episodes"),
    T("range-gamma", "train.gamma=1.5", "train.gamma"),
    T("range-lr-negative", "train.lr=-0.1", "train.lr"),
    T("range-eps-end", "train.eps_end=2", "train.eps_end"),
    T("range-batch-over-buffer", "train.batch_size=5000", "train.batch_size"),
    T("range-seed-negative", "seed=-1", "seed"),
    T("range-n-agents-0", "n_agents=0", "n_agents"),
    T("range-hidden-0", "train.hidden=[0]", "train.hidden"),
    T("range-substeps-0", "env.substeps=0", "env.substeps"),
    T("range-checkpoint-every", "train.checkpoint_every=-1", "train.checkpoint_every"),
    T("range-eval-noise", "train.eval_noise=2", "train.eval_noise"),
    T("range-eval-team-sizes", "train.eval_team_sizes=[0]", "train.eval_team_sizes"),
    T("range-obstacle-radius", "env.obstacles=[[330,240,-5]]", "env.obstacles[0]"),
    T("range-goal-line", "env.goal_line_x=700", "env.goal_line_x"),
    # choices
    T("choice-loss", "train.loss=l1", "train.loss"),
    # SPEC §1 "Learners"
    T("choice-learner", "train.learner=coma", "train.learner"),
    T("learner-agent-ids-not-shared", "train.agent_ids=10", "train.agent_ids"),
    T("learner-team-over-agent-ids", "train.learner=shared train.agent_ids=3", "n_agents"),
    T(
        "learner-test-team-over-agent-ids",
        "train.learner=shared train.agent_ids=5 train.eval_team_sizes=[3,6]",
        "train.eval_team_sizes",
    ),
    T("learner-double-dqn-team", "train.learner=qmix train.double_dqn=true", "train.double_dqn"),
    T("range-mixing-embed", "train.learner=qmix train.mixing_embed=0", "train.mixing_embed"),
    T("choice-task", "task=chess", "task"),
    T("choice-backend", "self_assembly_quick env.backend=ode", "env.backend"),
    T("pymunk-on-cuda", "self_assembly_quick env.backend=pymunk train.device=cuda", "env.backend"),
    # unknown keys
    T("unknown-top-level", "bogus=1", "bogus"),
    T("unknown-train-key", "train.bogus=1", "train.bogus"),
    T("unknown-env-key", "env.bogus=1", "env.bogus"),
    T("unknown-env-key-self-assembly", "self_assembly_quick env.goal=[1,2]", "env.goal"),
    # SPEC §1: ε falls
    T("eps-rising", "train.eps_init=0.1 train.eps_end=0.5", "train.eps_end"),
    # memory beyond the machine: the field and an estimate
    T("memory-buffer", "train.buffer_size=1000000000", "train.buffer_size", "needs about"),
    T("memory-hidden", "train.hidden=[1000000000]", "train.hidden", "needs about"),
    T("memory-episodes", "train.episodes=100000000000", "train.episodes", "needs about"),
    T("memory-many-runs", "train.runs=100000000", "train.runs", "needs about"),
    # layouts that cannot hold the team, or cannot be run
    T("team-too-large", "n_agents=1000", "n_agents", "at most"),
    T("team-too-large-self-assembly", "self_assembly_quick n_agents=100000", "n_agents", "at most"),
    T("goal-behind-box", "env.goal=[50,240]", "env.goal"),
    T("box-in-wall", "env.box_start=[20,240,90]", "env.box_start"),
    T("box-on-obstacle", "env.box_start=[330,240,0]", "env.box_start", "obstacles[0]"),
    T("box-on-target", "self_assembly_quick env.box_start=[500,400,0]", "env.box_start"),
    # devices
    T("device-cuda-9", "train.device=cuda:9", "train.device"),
    T("device-tpu", "train.device=tpu", "train.device"),
    # a list of values for a reward parameter: one run directory per value
    T("w-f-duplicates", "env.w_f=[1,1]", "env.w_f"),
    T("w-f-list-bad-value", "env.max_steps=[10,0]", "env.max_steps"),
    # malformed overrides
    T("override-no-key", "=3", "=3"),
    T("override-empty-part", "train..lr=1", "train..lr"),
    T("override-section-as-value", "train=3", "train: "),
    T("override-into-a-value", "n_agents.x=1", "n_agents"),
    T("override-not-key-value", "box_pushing_quick oops", "oops"),
    T("override-bad-yaml", "train.hidden=[1,", "train.hidden"),
    # names and folders
    T("name-with-slash", "train.name=a/b", "train.name"),
    T("name-of-a-finished-run", "train.name=ok", "train.name"),
    C("out-dir-is-a-file", "train --no-progress train.out_dir={file}", "train.out_dir"),
    C("out-dir-under-a-file", "train --no-progress train.out_dir={file}/sub", "train.out_dir"),
    C("source-no-preset", "train no_such_preset train.out_dir={runs}", "no_such_preset"),
    C("source-missing-yaml", "train {tmp}/missing.yaml train.out_dir={runs}", "{tmp}/missing.yaml"),
]

YAML_FILES = [
    C(
        "yaml-duplicate-top-key",
        "train {cfg} train.out_dir={runs}",
        "{cfg}",
        "twice",
        setup=[write("{cfg}", "n_agents: 2\nseed: 1\nn_agents: 3\n")],
    ),
    C(
        "yaml-duplicate-nested-key",
        "train {cfg} train.out_dir={runs}",
        "{cfg}",
        "twice",
        setup=[write("{cfg}", "train:\n  lr: 0.1\n  runs: 2\n  lr: 0.2\n")],
    ),
    C(
        "yaml-top-level-list",
        "train {cfg} train.out_dir={runs}",
        "{cfg}",
        setup=[write("{cfg}", "- 1\n- 2\n")],
    ),
    C(
        "yaml-empty-config",
        "train {cfg} train.out_dir={runs}",
        "{cfg}",
        "holds nothing",
        setup=[write("{cfg}", "")],
    ),
    C(
        "yaml-config-of-comments-only",
        "train {cfg} train.out_dir={runs}",
        "{cfg}",
        "holds nothing",
        setup=[write("{cfg}", "# nothing set yet\n\n")],
    ),
    C(
        "yaml-top-level-scalar",
        "train {cfg} train.out_dir={runs}",
        "{cfg}",
        setup=[write("{cfg}", "42\n")],
    ),
    C("yaml-binary", "train {cfg} train.out_dir={runs}", "{cfg}", setup=[write("{cfg}", GARBAGE)]),
    C(
        "yaml-syntax",
        "train {cfg} train.out_dir={runs}",
        "{cfg}",
        setup=[write("{cfg}", "train: [1, 2\nseed: 0\n")],
    ),
    C(
        "yaml-tag-runs-nothing",
        "train {cfg} train.out_dir={runs}",
        "{cfg}",
        setup=[write("{cfg}", RUN_TAG + "\n")],
    ),
    C(
        "yaml-tag-as-value",
        "train {cfg} train.out_dir={runs}",
        "{cfg}",
        setup=[write("{cfg}", f"seed: {RUN_TAG}\n")],
    ),
    C(
        "yaml-bad-value-in-file",
        "train {cfg} train.out_dir={runs}",
        "train.lr",
        setup=[write("{cfg}", "train:\n  lr: -1\n")],
    ),
    C(
        "yaml-override-tag",
        f"train --no-progress train.out_dir={{runs}} 'seed={RUN_TAG}'",
        "seed",
    ),
    STUDY("study-empty-yaml", "", "{sy}", setup=[write("{sy}", "")]),
    STUDY("study-missing-name", "", "name", setup=[study(name=None)]),
    STUDY("study-unknown-key", "", "bogus", setup=[study(bogus=1)]),
    STUDY("study-bad-scale-key", "", "scales.huge", setup=[study(scales={"huge": {}})]),
    STUDY(
        "study-scale-grid-not-in-grid",
        "",
        "scales.quick.grid.seed",
        setup=[study(scales={"quick": {"grid": {"seed": [1, 2]}}})],
    ),
    STUDY("study-empty-grid", "", "grid", setup=[study(grid={})]),
    STUDY("study-grid-duplicates", "", "grid.n_agents", setup=[study(grid={"n_agents": [2, 2]})]),
    STUDY("study-name-with-slash", "", "name", setup=[study(name="a/b")]),
    STUDY("study-eval-noise", "", "eval.noise", setup=[study(eval={"noise": [2]})]),
    STUDY("study-eval-select-bogus", "", "eval.select", setup=[study(eval={"select": "all"})]),
    STUDY(
        "study-eval-max-steps-negative",
        "",
        "eval.max_steps",
        setup=[study(eval={"max_steps": -1})],
    ),
    STUDY(
        "study-eval-max-steps-float",
        "",
        "eval.max_steps",
        setup=[study(eval={"max_steps": 20.5})],
    ),
    STUDY(
        "study-eval-team-sizes-too-large",
        "",
        "eval.team_sizes",
        setup=[study(eval={"noise": [0.1], "team_sizes": [1000]})],
    ),
    STUDY("study-cell-team-too-large", "", "n_agents", setup=[study(grid={"n_agents": [1000]})]),
    STUDY(
        "study-bad-override-value",
        "",
        "train.lr",
        setup=[study(overrides={**TINY_STUDY["overrides"], "train.lr": -1})],
    ),
    STUDY(
        "study-duplicate-key",
        "",
        "{sy}",
        "twice",
        setup=[write("{sy}", "name: a\ngrid: {n_agents: [2]}\nname: b\n")],
    ),
    STUDY("study-top-level-list", "", "{sy}", setup=[write("{sy}", "- name\n- grid\n")]),
    STUDY("study-binary", "", "{sy}", setup=[write("{sy}", GARBAGE)]),
    STUDY("study-syntax", "", "{sy}", setup=[write("{sy}", "name: [tiny\n")]),
    STUDY(
        "study-tag-runs-nothing",
        "",
        "{sy}",
        setup=[write("{sy}", f"name: {RUN_TAG}\ngrid: {{n_agents: [2]}}\n")],
    ),
    STUDY("study-no-such-preset", "", "no_such_study", source="no_such_study"),
    STUDY("study-missing-file", "", "{tmp}/missing.yaml", source="{tmp}/missing.yaml"),
    STUDY("study-override-sets-grid-key", "n_agents=3", "n_agents"),
    STUDY("study-override-not-key-value", "oops", "oops"),
    STUDY("study-override-unknown-key", "train.bogus=1", "train.bogus"),
    STUDY("study-other-overrides-than-started", "train.lr=0.5", "{study}"),
    STUDY(
        "study-record-broken",
        "",
        "{study}/study.yaml",
        setup=[study(), garbage("{study}/study.yaml")],
    ),
    STUDY(
        "study-status-record-broken",
        "--status",
        "{study}/study.yaml",
        setup=[study(), write("{study}/study.yaml", "study: [\n")],
    ),
    STUDY(
        "study-cell-config-broken",
        "",
        "{cell}/config.yaml",
        setup=[study(), write("{cell}/config.yaml", "train: [\n")],
    ),
]

PATHS = [
    EVAL("eval-out-is-a-file", "--out {file}", "--out"),
    EVAL("eval-out-under-a-file", "--out {file}/tables", "--out"),
    EVAL("eval-out-is-a-run-file", "--out {run}/summary.json --force", "--out"),
    C("eval-missing-dir", "eval {tmp}/missing", "{tmp}/missing"),
    C("eval-not-a-run", "eval {empty}", "{empty}"),
    C("eval-a-file", "eval {file}", "{file}"),
    C("eval-a-study-dir", "eval {study}", "{study}"),
    C("eval-tables-held-without-force", "eval {cell} --no-progress", "--out"),
    RENDER("render-out-exists", "--out {taken_png}", "--out"),
    RENDER("render-out-run-file", "--out {run}/trajectory.png", "--out"),
    RENDER("render-out-run-file-forced", "--out {run}/trajectory.png --force", "--out"),
    RENDER("render-out-cell-file-forced", "--out {cell}/trajectory.png --force", "--out"),
    RENDER("render-out-run-summary", "--out {run}/summary.json --force", "--out"),
    RENDER("render-out-wrong-suffix", "--out {tmp}/picture.jpg", "--out"),
    RENDER("render-out-no-suffix", "--out {tmp}/picture", "--out"),
    RENDER(
        "render-out-is-a-folder",
        "--out {tmp}/folder.png",
        "--out",
        setup=[write("{tmp}/folder.png/inside.txt", "x\n")],
    ),
    RENDER("render-out-under-a-file", "--out {file}/picture.png", "--out"),
    RENDER("render-bad-config", "--out {tmp}/p.png train.lr=abc", "train.lr"),
    RENDER("render-heuristic-alone", "--out {tmp}/p.png n_agents=1", "n_agents"),
    RENDER("render-scale-0", "--out {tmp}/p.png --scale 0", "--scale"),
    RENDER("render-every-0", "--out {tmp}/p.png --every 0", "--every"),
    RENDER(
        "render-heuristic-self-assembly",
        "self_assembly_quick --out {tmp}/p.png --policy heuristic",
        "--policy",
    ),
    BENCH("bench-json-exists", "--json {taken_json}", "--json"),
    BENCH("bench-schedule-only-env", "--schedule", "--schedule", "--only env"),
    BENCH("bench-against-without-schedule", "--against {tmp}", "--against", "--schedule"),
    C(
        "bench-against-not-a-tree",
        "bench --quick --only train --schedule --against {tmp}",
        "--against",
        "{tmp}",
        "not a sosrl source tree",
    ),
    BENCH("bench-json-run-summary-forced", "--json {run}/summary.json --force", "--json"),
    BENCH("bench-json-cell-results-forced", "--json {cell}/eval/results.json --force", "--json"),
    BENCH("bench-json-wrong-suffix", "--json {tmp}/bench.txt", "--json"),
    BENCH("bench-json-under-a-file", "--json {file}/bench.json", "--json"),
    BENCH("bench-json-no-suffix", "--json {empty}", "--json"),
    BENCH(
        "bench-json-is-a-folder",
        "--json {tmp}/folder.json",
        "--json",
        setup=[write("{tmp}/folder.json/inside.txt", "x\n")],
    ),
    C("bench-tables-missing", "bench --tables {tmp}/missing.json", "{tmp}/missing.json"),
    C("bench-tables-garbage", "bench --tables {run}/networks.pt", "{run}/networks.pt"),
    C("bench-tables-not-bench", "bench --tables {run}/summary.json", "{run}/summary.json"),
]

ARTEFACTS = [
    # sosrl eval of a copied run whose files are broken
    EVAL("eval-networks-garbage", "", "{run}/networks.pt", setup=[garbage("{run}/networks.pt")]),
    EVAL("eval-networks-truncated", "", "{run}/networks.pt", setup=[truncate("{run}/networks.pt")]),
    EVAL(
        "eval-networks-key-removed",
        "",
        "{run}/networks.pt",
        setup=[torch_drop("{run}/networks.pt", "weights")],
    ),
    EVAL(
        "eval-networks-wrong-shape",
        "",
        "{run}/networks.pt",
        setup=[torch_edit("{run}/networks.pt", _wrong_shape("weights"))],
    ),
    EVAL(
        "eval-networks-other-runs",
        "",
        "{run}/networks.pt",
        setup=[torch_edit("{run}/networks.pt", _set("runs", 3))],
    ),
    EVAL("eval-networks-missing", "", "networks.pt", setup=[remove("{run}/networks.pt")]),
    EVAL(
        "eval-summary-broken-json",
        "",
        "{run}/summary.json",
        setup=[write("{run}/summary.json", '{"task": "box_pushing", ')],
    ),
    EVAL(
        "eval-summary-not-object",
        "",
        "{run}/summary.json",
        setup=[write("{run}/summary.json", "[1, 2]\n")],
    ),
    EVAL(
        "eval-summary-runs-string",
        "",
        "{run}/summary.json",
        setup=[json_edit("{run}/summary.json", _set("runs", "2"))],
    ),
    EVAL(
        "eval-summary-outcome-count",
        "",
        "{run}/summary.json",
        setup=[json_edit("{run}/summary.json", _set_greedy("outcome", [2, 2, 2]))],
    ),
    EVAL(
        "eval-summary-outcome-bad-value",
        "",
        "{run}/summary.json",
        setup=[json_edit("{run}/summary.json", _set_greedy("outcome", [2, 99]))],
    ),
    EVAL("eval-summary-binary", "", "{run}/summary.json", setup=[garbage("{run}/summary.json")]),
    EVAL(
        "eval-config-broken-yaml",
        "",
        "{run}/config.yaml",
        setup=[write("{run}/config.yaml", "train: [\n")],
    ),
    EVAL(
        "eval-config-bad-value",
        "",
        "{run}/config.yaml",
        "train.lr",
        setup=[yaml_set("{run}/config.yaml", "train.lr", -1)],
    ),
    EVAL(
        "eval-config-other-team",
        "",
        "{run}/networks.pt",
        setup=[yaml_set("{run}/config.yaml", "n_agents", 3)],
    ),
    # sosrl train --resume of a copied run whose files are broken
    RESUME(
        "resume-checkpoint-truncated",
        "{run}/checkpoint.pt",
        setup=[truncate("{run}/checkpoint.pt")],
    ),
    RESUME(
        "resume-checkpoint-garbage", "{run}/checkpoint.pt", setup=[garbage("{run}/checkpoint.pt")]
    ),
    RESUME(
        "resume-checkpoint-no-optim",
        "{run}/checkpoint.pt",
        "optim",
        setup=[torch_drop("{run}/checkpoint.pt", "optim")],
    ),
    RESUME(
        "resume-checkpoint-no-configs",
        "{run}/checkpoint.pt",
        "configs",
        setup=[torch_drop("{run}/checkpoint.pt", "configs")],
    ),
    RESUME(
        "resume-checkpoint-old-format",
        "{run}/checkpoint.pt",
        setup=[torch_edit("{run}/checkpoint.pt", _set("format", "sosrl.checkpoint/4"))],
    ),
    RESUME(
        "resume-checkpoint-not-a-dict",
        "{run}/checkpoint.pt",
        setup=[torch_edit("{run}/checkpoint.pt", lambda _: [1, 2, 3])],
    ),
    RESUME(
        "resume-checkpoint-wrong-shape",
        "{run}/checkpoint.pt",
        setup=[torch_edit("{run}/checkpoint.pt", _wrong_shape("loss"))],
    ),
    RESUME(
        "resume-config-lr-changed",
        "{run}/checkpoint.pt",
        "train.lr",
        setup=[yaml_set("{run}/config.yaml", "train.lr", 0.5)],
    ),
    RESUME(
        "resume-config-seed-changed",
        "{run}/checkpoint.pt",
        "seed",
        setup=[yaml_set("{run}/config.yaml", "seed", 7)],
    ),
    RESUME(
        "resume-config-team-changed",
        "{run}/checkpoint.pt",
        "n_agents",
        setup=[yaml_set("{run}/config.yaml", "n_agents", 3)],
    ),
    RESUME(
        "resume-config-broken-yaml",
        "{run}/config.yaml",
        setup=[write("{run}/config.yaml", "train: [\n")],
    ),
    RESUME(
        "resume-config-bad-device",
        "train.device",
        setup=[yaml_set("{run}/config.yaml", "train.device", "cuda:9")],
    ),
    RESUME("resume-config-missing", "--resume", setup=[remove("{run}/config.yaml")]),
    RESUME("resume-with-overrides", "--resume", extra="train.lr=0.1"),
    C("resume-missing-dir", "train --no-progress --resume {tmp}/missing", "--resume"),
    C("resume-not-a-run", "train --no-progress --resume {empty}", "--resume"),
    # sosrl report of a copied study whose files are broken
    REPORT(
        "report-episodes-truncated", "{cell}/episodes.npz", setup=[truncate("{cell}/episodes.npz")]
    ),
    REPORT(
        "report-episodes-garbage", "{cell}/episodes.npz", setup=[garbage("{cell}/episodes.npz")]
    ),
    REPORT(
        "report-results-broken-json",
        "{cell}/eval/results.json",
        setup=[write("{cell}/eval/results.json", '[{"test": ')],
    ),
    REPORT(
        "report-results-not-rows",
        "{cell}/eval/results.json",
        setup=[write("{cell}/eval/results.json", '{"test": "greedy"}')],
    ),
    REPORT(
        "report-cell-yaml-broken",
        "{cell}/cell.yaml",
        setup=[write("{cell}/cell.yaml", "n_agents: [\n")],
    ),
    REPORT("report-cell-yaml-list", "{cell}/cell.yaml", setup=[write("{cell}/cell.yaml", "- 2\n")]),
    REPORT(
        "report-study-yaml-broken",
        "{study}/study.yaml",
        setup=[write("{study}/study.yaml", "study: {name: [\n")],
    ),
    REPORT("report-study-yaml-binary", "{study}/study.yaml", setup=[garbage("{study}/study.yaml")]),
    REPORT(
        "report-summary-broken", "{cell}/summary.json", setup=[write("{cell}/summary.json", "{")]
    ),
    REPORT(
        "report-config-broken",
        "{cell}/config.yaml",
        setup=[write("{cell}/config.yaml", "seed: [\n")],
    ),
    REPORT("report-no-finished-cell", "{study}", setup=[remove("{cell}/eval/results.json")]),
    C("report-missing-dir", "report {tmp}/missing", "{tmp}/missing"),
    C("report-a-run-dir", "report {run}", "{run}"),
]

ARGUMENTS = [
    C("train-threads-0", "train --no-progress --threads 0 train.out_dir={runs}", "--threads"),
    C("train-threads-abc", "train --threads abc", "--threads", argparse=True),
    C("train-unknown-option", "train n_agents=3 --threds 2", "--threds", argparse=True),
    C("resume-threads-0", "train --resume {run} --threads 0", "--threads"),
    EVAL("eval-team-sizes-0", "--team-sizes 0", "--team-sizes"),
    EVAL("eval-team-sizes-reversed", "--team-sizes 5-2", "--team-sizes"),
    EVAL("eval-team-sizes-words", "--team-sizes a-b", "--team-sizes"),
    EVAL("eval-team-sizes-too-large", "--team-sizes 1000", "--team-sizes"),
    EVAL("eval-noise-2", "--noise 2", "--noise"),
    EVAL("eval-noise-negative", "--noise=-0.1", "--noise"),
    EVAL("eval-noise-abc", "--noise abc", "--noise"),
    EVAL("eval-noise-empty", "--noise ,", "--noise"),
    EVAL("eval-episodes-0", "--episodes 0", "--episodes"),
    EVAL("eval-sets-0", "--sets 0", "--sets"),
    EVAL("eval-max-steps-negative", "--max-steps=-1", "--max-steps"),
    EVAL("eval-max-steps-abc", "--max-steps abc", "--max-steps", argparse=True),
    EVAL("eval-select-bogus", "--select all", "--select"),
    EVAL("eval-select-empty", "--select=", "--select"),
    EVAL("eval-device-tpu", "--device tpu", "--device"),
    EVAL("eval-device-cuda-9", "--device cuda:9", "--device"),
    EVAL("eval-episodes-abc", "--episodes abc", "--episodes", argparse=True),
    EVAL("eval-unknown-option", "--bogus", "--bogus", argparse=True),
    STUDY("study-cluster-bogus", "--cluster bogus", "--cluster"),
    STUDY("study-cluster-local-0", "--cluster local:0", "--cluster"),
    STUDY("study-lease-timeout-0", "--lease-timeout 0", "--lease-timeout"),
    STUDY("study-lease-timeout-nan", "--lease-timeout nan", "--lease-timeout"),
    STUDY("study-threads-0", "--threads 0", "--threads"),
    STUDY("study-pack-max-0", "--pack-max 0", "--pack-max"),
    STUDY("study-dashboard-alone", "--dashboard", "--dashboard"),
    STUDY("study-out-is-a-file", "--out {file}", "--out"),
    STUDY("study-out-under-a-file", "--out {file}/sub", "--out"),
    STUDY("study-scale-bogus", "--scale huge", "--scale", argparse=True),
    STUDY("study-unknown-option", "--bogus", "--bogus", argparse=True),
    BENCH("bench-threads-0", "--threads 0", "--threads"),
    BENCH("bench-envs-0", "--envs 0", "--envs"),
    BENCH("bench-runs-abc", "--runs abc", "--runs"),
    BENCH("bench-agents-0", "--agents 0", "--agents"),
    BENCH("bench-study-runs-0", "--study-runs 0", "--study-runs"),
    BENCH("bench-device-tpu", "--device tpu", "--device"),
    BENCH("bench-breakdown-env-only", "--breakdown", "--breakdown"),
    BENCH("bench-learners-unknown", "--learners iql,coma", "--learners"),
    BENCH("bench-learners-twice", "--learners vdn,vdn", "--learners"),
    BENCH("bench-learners-env-only", "--learners vdn", "--learners"),
    BENCH("bench-only-bogus", "--only gpu", "--only", argparse=True),
    RENDER("render-no-out", "", "--out", argparse=True),
    C("report-unknown-option", "report {study} --bogus", "--bogus", argparse=True),
    C("doctor-missing-dir", "doctor {tmp}/missing", "{tmp}/missing"),
    C("doctor-not-a-run", "doctor {empty}", "{empty}"),
    C("doctor-a-file", "doctor {file}", "{file}"),
    C("unknown-command", "frobnicate", "frobnicate", argparse=True),
    COMPARE("compare-no-such-run", "", "RUN_DIR", run="{tmp}/missing"),
    COMPARE("compare-study-dir", "", "RUN_DIR", run="{study}"),
    COMPARE(
        "compare-episodes-truncated", "", "episodes.npz", setup=[truncate("{run}/episodes.npz")]
    ),
    COMPARE("compare-reference-missing", "--reference {tmp}/none.csv", "{tmp}/none.csv"),
    COMPARE(
        "compare-reference-no-header",
        "",
        "ref.csv",
        "window_start",
        setup=[write("{tmp}/ref.csv", "0,2,0.5\n")],
    ),
    COMPARE(
        "compare-reference-fraction-over-1",
        "",
        "ref.csv",
        "[0, 1]",
        setup=[write("{tmp}/ref.csv", "window_start,window_end,a\n0,2,50\n")],
    ),
    COMPARE("compare-out-not-empty", "--out {studies}", "--out"),
    COMPARE("compare-out-a-file", "--out {file}", "--out"),
    COMPARE("compare-label-with-slash", "--label a/b", "--label"),
    COMPARE("compare-labels-too-many", "--label a --label b", "--label"),
    C("compare-no-reference", "compare {run} --out {tmp}/cmp", "--reference", argparse=True),
    STUDY("study-estimate-with-status", "--estimate --status", "--estimate"),
    STUDY("study-estimate-override-sets-grid-key", "--estimate n_agents=3", "n_agents"),
    STUDY("study-estimate-no-medium-scale", "--estimate --scale medium", "--scale"),
    STUDY("study-estimate-other-overrides", "--estimate train.lr=0.5", "{study}"),
    STUDY("study-estimate-no-such-preset", "--estimate", "no_such_study", source="no_such_study"),
]

CASES = [*CONFIG_VALUES, *YAML_FILES, *PATHS, *ARTEFACTS, *ARGUMENTS]


def test_the_cases_have_distinct_ids_and_are_many():
    ids = [c.id for c in CASES]
    assert len(set(ids)) == len(ids), [i for i in ids if ids.count(i) > 1]
    assert len(CASES) >= 80


@pytest.mark.parametrize("case", CASES, ids=lambda c: c.id)
def test_a_bad_input_is_refused_in_one_line_and_changes_no_file(case, world, capsys):
    for step in case.setup:
        step(world)
    argv = [world.expand(a) for a in case.argv]
    names = [world.expand(n) for n in case.names]
    command = argv[0]
    before = snapshot(world.root)
    capsys.readouterr()
    problems = []
    if case.argparse:
        with pytest.raises(SystemExit) as stop:
            main(argv)
        err = capsys.readouterr().err
        if stop.value.code != 2:
            problems.append(f"exit status {stop.value.code!r}, not 2")
        lines = err.strip().splitlines() or [""]
        prog = "sosrl" if command == "frobnicate" else f"sosrl {command}"
        message = lines[-1]
        if not (lines[0].startswith("usage:") and message.startswith(f"{prog}: error: ")):
            problems.append(f"not argparse's usage and error lines: {err!r}")
    else:
        try:
            code = main(argv)
        except SystemExit as stop:
            code = stop.code
        except WorkStarted as err:
            code = None
            problems.append(str(err))
        except Exception as err:  # a bug: the user would see a traceback
            code = None
            problems.append(f"a traceback: {type(err).__name__}: {' '.join(str(err).split())}")
        err = capsys.readouterr().err
        message = err.rstrip("\n")
        if code is not None and code != 2:
            problems.append(f"exit status {code!r}, not 2")
        if code is not None and not (
            err.startswith(f"sosrl {command}: error: ") and err.count("\n") == 1
        ):
            problems.append(f"not one line 'sosrl {command}: error: ...': {err!r}")
    if "Traceback" in err:
        problems.append("a traceback on stderr")
    if message:  # the names are looked for in the message proper, after its prefix
        text = message.split(": error: ", 1)[-1]
        missing = [n for n in names if n not in text]
        if missing:
            problems.append(f"the message does not name {missing}: {message!r}")
    changed = changes(before, snapshot(world.root))
    if changed:
        problems.append(f"files changed: {changed}")
    assert not problems, f"sosrl {shlex.join(case.argv)}: " + " | ".join(problems)


# --------------------------------------------------------------------------------------------
# sosrl doctor: exit status 1, the broken file named in its report, nothing written
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class DoctorCase:
    id: str
    target: str
    broken: str
    """The broken file's path as the report shows it (relative to the directory examined)."""
    setup: tuple[Setup, ...]


def D(id: str, target: str, broken: str, *setup: Setup) -> DoctorCase:
    return DoctorCase(id, target, broken, setup)


DOCTOR_CASES = [
    D("checkpoint-truncated", "{run}", "checkpoint.pt", truncate("{run}/checkpoint.pt")),
    D("checkpoint-garbage", "{run}", "checkpoint.pt", garbage("{run}/checkpoint.pt")),
    D(
        "checkpoint-no-optim",
        "{run}",
        "checkpoint.pt",
        torch_drop("{run}/checkpoint.pt", "optim"),
    ),
    D(
        "checkpoint-no-configs",
        "{run}",
        "checkpoint.pt",
        torch_drop("{run}/checkpoint.pt", "configs"),
    ),
    D("networks-garbage", "{run}", "networks.pt", garbage("{run}/networks.pt")),
    D("networks-no-weights", "{run}", "networks.pt", torch_drop("{run}/networks.pt", "weights")),
    D(
        "networks-wrong-shape",
        "{run}",
        "networks.pt",
        torch_edit("{run}/networks.pt", _wrong_shape("weights")),
    ),
    D("summary-broken-json", "{run}", "summary.json", write("{run}/summary.json", "{")),
    D(
        "summary-runs-string",
        "{run}",
        "summary.json",
        json_edit("{run}/summary.json", _set("runs", "2")),
    ),
    D(
        "summary-outcome-count",
        "{run}",
        "summary.json",
        json_edit("{run}/summary.json", _set_greedy("outcome", [2])),
    ),
    D(
        "config-lr-changed",
        "{run}",
        "checkpoint.pt",
        yaml_set("{run}/config.yaml", "train.lr", 0.5),
    ),
    D("config-broken", "{run}", "config.yaml", write("{run}/config.yaml", "train: [\n")),
    D("episodes-truncated", "{run}", "episodes.npz", truncate("{run}/episodes.npz")),
    D("trajectory-garbage", "{run}", "trajectory.png", garbage("{run}/trajectory.png")),
    D(
        "cell-episodes-truncated",
        "{study}",
        f"cells/{CELL}/episodes.npz",
        truncate("{cell}/episodes.npz"),
    ),
    D(
        "cell-results-broken",
        "{study}",
        f"cells/{CELL}/eval/results.json",
        write("{cell}/eval/results.json", "[{"),
    ),
    D("cell-yaml-broken", "{study}", f"cells/{CELL}/cell.yaml", write("{cell}/cell.yaml", "[\n")),
    D(
        "cell-networks-garbage",
        "{study}",
        f"cells/{CELL}/networks.pt",
        garbage("{cell}/networks.pt"),
    ),
    D("study-yaml-broken", "{study}", "study.yaml", write("{study}/study.yaml", "study: [\n")),
]


def test_doctor_finds_the_fixtures_healthy(world, capsys):
    for target in ("{run}", "{study}"):
        before = snapshot(world.root)
        assert main(["doctor", world.expand(target)]) == 0, capsys.readouterr().out
        assert "nothing to repair" in capsys.readouterr().out
        assert snapshot(world.root) == before


@pytest.mark.parametrize("case", DOCTOR_CASES, ids=lambda c: c.id)
def test_doctor_names_each_broken_file(case, world, capsys):
    for step in case.setup:
        step(world)
    before = snapshot(world.root)
    capsys.readouterr()
    code = main(["doctor", world.expand(case.target)])
    out, err = capsys.readouterr()
    assert code == 1, (code, out, err)
    assert not err, err
    flagged = [
        line
        for line in out.splitlines()
        if line.split()[:2] in (["broken", case.broken], ["broken", f"{case.broken}:"])
    ]
    assert flagged, f"{case.broken} is not reported broken:\n{out}"
    assert not changes(before, snapshot(world.root))


# --------------------------------------------------------------------------------------------
# --force does replace an ordinary file
# --------------------------------------------------------------------------------------------


def test_render_force_replaces_an_ordinary_file(tmp_path, capsys):
    out = tmp_path / "picture.png"
    out.write_bytes(b"an old picture\n")
    assert main(["render", "--frame", "--out", str(out)]) == 2  # kept without --force
    assert out.read_bytes() == b"an old picture\n"
    capsys.readouterr()
    assert main(["render", "--frame", "--out", str(out), "--force"]) == 0
    assert out.read_bytes().startswith(b"\x89PNG\r\n\x1a\n")
