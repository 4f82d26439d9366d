"""``sosrl report --beside``: a study's cells set beside another study's cells of the same names."""

import math

import pytest

from sosrl.studies.beside import markdown, noise_rows, score_rows


def cell(name, runs, score, sem):
    return {"cell": name, "runs": runs, "greedy_score": score, "greedy_sem": sem}


def transfer(name, trained, tested, noise, score, sem, sets=50):
    return {
        "cell": name,
        "trained": trained,
        "tested": tested,
        "noise": noise,
        "score_mean": score,
        "score_sem": sem,
        "sets": sets,
    }


def test_score_rows_set_each_cell_beside_its_namesake_with_the_sems_in_quadrature():
    mine = [cell("n_agents=1", 100, 90.0, 3.0), cell("n_agents=2", 100, 50.0, 5.0)]
    theirs = [cell("n_agents=2", 48, 20.0, 12.0), cell("n_agents=7", 48, 75.0, 6.0)]
    first, second = score_rows(mine, theirs)
    assert first["cell"] == "n_agents=1" and first["other_runs"] == 0  # the other lacks it
    assert math.isnan(first["other_greedy_score"]) and math.isnan(first["difference"])
    assert second["other_runs"] == 48 and second["other_greedy_score"] == 20.0
    assert second["difference"] == 30.0
    assert second["difference_sem"] == pytest.approx(13.0)  # hypot(5, 12)
    assert second["difference_in_sems"] == pytest.approx(30.0 / 13.0)
    assert [r["cell"] for r in score_rows(mine, theirs)] == ["n_agents=1", "n_agents=2"]


def test_noise_rows_are_the_tests_at_the_trained_size_at_every_level_either_study_tested():
    mine = [
        transfer("n_agents=2", 2, 2, 0.1, 95.0, 0.5),
        transfer("n_agents=2", 2, 2, 0.5, 55.0, 1.5),
        transfer("n_agents=2", 2, 3, 0.1, 10.0, 1.0),  # another size: not a noise row
    ]
    theirs = [transfer("n_agents=2", 2, 2, 0.1, 80.0, 2.0, sets=24)]
    rows = noise_rows(mine, theirs)
    assert [(r["noise"], r["score_mean"]) for r in rows] == [(0.1, 95.0), (0.5, 55.0)]
    assert rows[0]["other_score_mean"] == 80.0 and rows[0]["other_sets"] == 24
    assert math.isnan(rows[1]["other_score_mean"]) and rows[1]["other_sets"] == 0


def test_the_section_shows_the_signed_difference_and_a_dash_where_a_study_lacks_a_value():
    scores = score_rows(
        [cell("n_agents=2", 100, 50.0, 5.0), cell("n_agents=3", 100, 10.0, 3.0)],
        [cell("n_agents=2", 48, 20.0, 12.0), cell("n_agents=3", 48, 40.0, 4.0)],
    )
    noise = noise_rows([transfer("n_agents=2", 2, 2, 0.3, 70.0, 1.0)], [])
    magic = {"all": {"team_size": 2, "tied_sizes": [2], "score": 50.0, "size_interval_95": [2, 3]}}
    text = "\n".join(markdown(("paper", "medium"), "medium-dir", scores, noise, (magic, {})))
    assert "| n_agents=2 | 100 | 50.0 ± 5.0 | 48 | 20.0 ± 12.0 | +30.0 ± 13.0 | 2.3 |" in text
    assert "| n_agents=3 | 100 | 10.0 ± 3.0 | 48 | 40.0 ± 4.0 | -30.0 ± 5.0 | 6.0 |" in text
    assert "| n_agents=2 | 0.3 | 70.0 ± 1.0 | 50 | — | — |" in text
    assert "| all | 2 (50.0 %; 95 % interval N = 2–3) | — |" in text
