"""sosrl.studies.cost: a cell's seconds over its sittings by phase, and its runs' env steps,
read from its records (known answers on hand-written records)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from sosrl.studies import cost
from sosrl.studies.cells import CellData
from sosrl.studies.layout import add_sitting, write_task_record
from sosrl.studies.task import Phases


def _cell(run_dir: Path, lengths: np.ndarray | None = None) -> CellData:
    run_dir.mkdir(parents=True, exist_ok=True)
    return CellData(
        id=run_dir.name, values={}, n_agents=2, returns=np.zeros((1, 1)), components={},
        greedy_score=np.zeros(1), rows=[], run_dir=run_dir, lengths=lengths,
    )  # fmt: skip


def test_a_cells_cost_sums_each_phase_over_its_sittings_and_counts_the_rest_as_other(tmp_path):
    run = tmp_path / "n_agents=2"
    lengths = np.array([[10.0, 20.0, np.nan], [5.0, 5.0, 5.0], [100.0, np.nan, np.nan]])
    cell = _cell(run, lengths)
    add_sitting(run, "a", 1, 30.0, "abandoned")  # killed: its phases unknown
    add_sitting(run, "b", 2, 50.0, "failed", {"training": 40.0, "tests": 0.0})
    write_task_record(run, "c", 3, 100.0, True, {"training": 20.0, "tests": 70.0})
    (row,) = cost.cost_rows([cell])
    assert row["training"] == 60.0 and row["tests"] == 70.0
    assert row["seconds"] == 180.0  # 30 + 50 + 100
    assert row["other"] == 50.0  # the killed sitting's 30 and 10 s of the others' outside a phase
    assert row["sittings"] == 3 and row["all_sittings"] is True
    # Runs' env steps to their last episode: 30, 15 and 100.
    assert (row["run_steps_median"], row["run_steps_slowest"]) == (30, 100)


def test_a_record_from_before_sittings_were_counted_is_its_last_sitting_and_says_so(tmp_path):
    run = tmp_path / "n_agents=3"
    cell = _cell(run, np.ones((2, 4)))
    (run / "task.yaml").write_text(yaml.safe_dump({"host": "h", "pid": 1, "seconds": 539.2}))
    missing = _cell(tmp_path / "n_agents=4")  # no record at all: counted short, not refused
    old, none = cost.cost_rows([cell, missing])
    assert (old["training"], old["tests"], old["sittings"]) == (None, None, None)
    assert (old["seconds"], old["other"], old["all_sittings"]) == (539.2, 539.2, False)
    assert none["seconds"] == 0.0 and none["run_steps_slowest"] == 0
    text = "\n".join(cost.markdown([old, none]))
    assert "| n_agents=3 * | – | – | 539 | 539 | – | 4 | 4 |" in text
    assert "| all | **–** | **–** | **539** | **539** |" in text
    assert "its last sitting only" in text


def test_phases_count_a_phase_that_breaks_off_and_share_each_by_a_cells_part():
    phases = Phases()
    with phases.timing("training"):
        pass
    with pytest.raises(RuntimeError), phases.timing("tests"):
        raise RuntimeError("a test broke")
    assert phases.seconds["tests"] > 0.0 and phases.seconds["training"] > 0.0
    phases.seconds = {"training": 10.0, "tests": 4.0}
    assert phases.share(0.25) == {"training": 2.5, "tests": 1.0}
