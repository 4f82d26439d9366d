"""Build the reference window tables of the authors' logged training from their returns.

The authors' repository (github jihao2021/box-pushing) holds, for each seed S of their PyTorch
port's N = 5 training, ``DQN - PyTorch/DQN/NUM_AGENT05/<SSSS>/reward_output/
reward_history-NUM_AGENT05-SEED<SSSS>.csv``: five identical rows of the team's return in each of
8,000 episodes. An episode reached the goal iff its return exceeds 300 (a goal pays
0.6 · 900 = 540 and returns 540-700; no other episode returns more than ~140: checked against
the outcomes their log prints, docs/box_pushing.md "Parity with the authors' logs").

    python docs/data/authors_reference.py FILE [FILE ...]

reads the first row of each file (the seed is read from its name, ``SEED<S>``), and writes
``authors_dqn_pytorch_n5_windows.csv`` (each seed's goal fraction per 250-episode window) and
``authors_dqn_pytorch_n5_summary.csv`` (mean, SEM, min, quartiles, max over seeds, seeds at
>= 50 %) beside this script.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np

from sosrl.files import write_table
from sosrl.studies.reference import goal_fractions, summarise, windows_of, write_windows

GOAL_RETURN = 300.0
EPISODES, WINDOW = 8000, 250
HERE = Path(__file__).resolve().parent


def first_row(path: Path) -> np.ndarray:
    row = path.read_text().split("\n", 1)[0].strip().strip(",")
    values = np.array([float(v) for v in row.split(",")])
    if values.size != EPISODES:
        raise SystemExit(f"{path}: {values.size} returns in its first row, not {EPISODES}")
    return values


def main(paths: list[Path]) -> None:
    seeds = [int(re.search(r"seed0*(\d+)", p.name, re.IGNORECASE).group(1)) for p in paths]
    order = np.argsort(seeds)
    returns = np.stack([first_row(paths[i]) for i in order])  # [seeds, episodes]
    windows = windows_of(EPISODES, WINDOW)
    goal = returns > GOAL_RETURN
    fractions = goal_fractions(goal, np.full(len(paths), EPISODES), windows)
    names = [f"seed{seeds[i]}" for i in order]
    write_windows(HERE / "authors_dqn_pytorch_n5_windows.csv", windows, fractions, names)
    write_table(summarise(fractions, windows), HERE / "authors_dqn_pytorch_n5_summary")
    (HERE / "authors_dqn_pytorch_n5_summary.json").unlink()  # the CSV is the table
    print(f"{len(paths)} seeds, {int(goal.sum())} goal episodes of {goal.size}")


if __name__ == "__main__":
    main([Path(p) for p in sys.argv[1:]])
