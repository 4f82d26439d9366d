"""The authors' schedule of two sosrl source trees, timed in turns on one machine.

``sosrl bench --schedule --against DIR`` answers "how much faster is this tree's env step than
that one's", for ``DIR`` any other checkout of sosrl (an older commit, a branch): the figure a
change to the trainer is judged by. Each tree runs in a child process of its own
(``PYTHONPATH=<tree>``, this interpreter and its installed packages) that builds the trainer of
:data:`~sosrl.bench.schedule.PRESET` at R runs of N agents as that tree builds it, warms it up
past its first updates (and compilation), and then times its env step whenever the parent asks.
The parent asks the children in turns, a round at a time with the order alternating, and keeps
each one's median round: the trees are compared at one machine speed, as the rows of one
``sosrl bench`` run are, while the idle child waits on its pipe.

The child's code uses only what every sosrl tree since the many-runs trainer has:
``load_config``, ``build_learner``, the learner's ``collector`` and the loop's ``iteration``
(``sosrl.trainers.loop``, or ``sosrl.trainers.iql`` in older trees).
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

from sosrl.bench.schedule import PRESET
from sosrl.config import ConfigError

CHILD = r"""
import json, sys, time
import torch
torch.set_num_threads(int(sys.argv[5]))
from sosrl.experiment import load_config
from sosrl.trainers.learner import build_learner
runs, agents, compile = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3] == "1"
overrides = [f"train.runs={runs}", f"n_agents={agents}", f"train.compile={compile}",
             "train.learning_starts=0"]
learner = build_learner(load_config(sys.argv[4], overrides))
size = learner.pack.base.train.batch_size
try:
    from sosrl.trainers.loop import step_learner
    def step():
        step_learner(learner)
except ImportError:  # trees before step_learner: one collector batch an env step
    try:
        from sosrl.trainers.loop import iteration
    except ImportError:  # trees before the loop's module was named for every learner
        from sosrl.trainers.iql import iteration
    batches = iter(learner.collector)
    def step():
        iteration(learner, next(batches), size)
for _ in range(size + 60):
    step()
print(json.dumps({"ready": __import__("sosrl").__file__}), flush=True)
for line in sys.stdin:
    seconds = float(line)
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds or n < 3:
        step()
        n += 1
    print(json.dumps({"ms": 1e3 * (time.perf_counter() - start) / n}), flush=True)
"""
"""The child's program: build, warm up, then one timed round per line of its stdin."""


def check_tree(path: Path, field: str = "--against") -> Path:
    """``path`` as a sosrl source tree (a folder holding ``sosrl/__init__.py``), resolved; a
    clear error naming ``field`` otherwise."""
    if not (path / "sosrl" / "__init__.py").is_file():
        raise ConfigError(field, str(path), "is not a sosrl source tree (no sosrl/__init__.py)")
    return path.resolve()


def tree_commit(tree: Path) -> str | None:
    """The commit a git checkout ``tree`` is at (short hash, ``+`` when it has uncommitted
    changes), or None where it is not one."""

    def git(*args: str) -> str:
        run = subprocess.run(["git", "-C", str(tree), *args], capture_output=True, text=True)
        if run.returncode:
            raise OSError(run.stderr)
        return run.stdout.strip()

    try:
        head = git("rev-parse", "--short", "HEAD")
        dirty = git("status", "--porcelain", "--untracked-files=no")
    except OSError:
        return None
    return head + ("+" if dirty else "")


class Child:
    """One tree's trainer in a process of its own (see the module docstring)."""

    def __init__(
        self, tree: Path, preset: str, runs: int, agents: int, compile: bool, threads: int
    ):
        env = {**os.environ, "PYTHONPATH": str(tree)}
        argv = [sys.executable, "-c", CHILD, str(runs), str(agents), str(int(compile)), preset]
        self.tree = tree
        self.proc = subprocess.Popen(
            [*argv, str(threads)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            env=env,
            cwd=tree,
        )
        self.module = self._read()["ready"]
        """The ``sosrl/__init__.py`` the child imported: proof it runs ``tree``'s code."""

    def _read(self) -> dict:
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline()
        if not line:
            code = self.proc.wait()
            raise RuntimeError(f"the trainer of {self.tree} stopped (exit {code})")
        return json.loads(line)

    def time(self, seconds: float) -> float:
        """Milliseconds per env step over one round of at least ``seconds``."""
        assert self.proc.stdin is not None
        self.proc.stdin.write(f"{seconds}\n")
        self.proc.stdin.flush()
        return float(self._read()["ms"])

    def close(self) -> None:
        if self.proc.stdin is not None:
            self.proc.stdin.close()
        self.proc.wait(timeout=60)


def time_trees(
    trees: dict[str, Path],
    preset: str,
    runs: int,
    agents: int,
    compile: bool,
    min_time: float,
    threads: int = 1,
    rounds: int = 5,
) -> dict[str, float]:
    """Milliseconds per env step of each named tree's trainer of ``preset``, timed in turns:
    ``rounds`` rounds of ``min_time / rounds`` seconds each, the order alternating, the median
    round kept. The children are built one after another (a compile is not timed)."""
    children = {}
    try:
        for name, tree in trees.items():
            children[name] = Child(tree, preset, runs, agents, compile, threads)
        per_round: dict[str, list[float]] = {name: [] for name in trees}
        names = list(trees)
        for r in range(rounds):
            for name in names[r % len(names) :] + names[: r % len(names)]:
                per_round[name].append(children[name].time(min_time / rounds))
        return {name: statistics.median(ms) for name, ms in per_round.items()}
    finally:
        for child in children.values():
            child.close()


def bench_trees(
    trees: dict[str, Path], runs: int, agents: int, compile: bool, min_time: float, threads: int
) -> dict[str, object]:
    """Time :data:`~sosrl.bench.schedule.PRESET`'s trainer of ``trees`` (``"this"`` and
    ``"against"``) in turns, print it, and return it with each tree's commit (``sosrl
    bench``'s ``against``)."""
    ms = time_trees(trees, PRESET, runs, agents, compile, min_time, threads)
    mode = "compiled" if compile else "eager"
    print(f"\nthe authors' schedule's trainer, R = {runs}, {mode}, in turns: ms/env step")
    commits = {name: tree_commit(tree) for name, tree in trees.items()}
    for name, tree in trees.items():
        print(f"  {name:<10}{ms[name]:>10.2f}  {tree} ({commits[name] or 'not a git checkout'})")
    speedup = ms["against"] / ms["this"]
    print(f"  this tree is {speedup:.2f}x as fast")
    return {
        "compiled": compile,
        "runs": runs,
        "this": str(trees["this"]),
        "against": str(trees["against"]),
        "this_commit": commits["this"],
        "against_commit": commits["against"],
        "this_ms": ms["this"],
        "against_ms": ms["against"],
        "speedup": speedup,
    }
