"""A cell's tests recorded as they are played (studies.layout.PARTIAL_EVAL): the record is used
only under the same eval values, seed and networks it was made under."""

from __future__ import annotations

import dataclasses

from sosrl.rundir.evaluate import EvalConfig
from sosrl.studies.layout import partial_eval, save_partial_eval

ROW = {"test": "transfer", "noise": 0.1, "tested": 2, "score_mean": 50.0}


def test_a_partial_evaluation_is_used_only_under_what_it_was_made_under(tmp_path):
    run = tmp_path / "n_agents=2"
    (run / "eval").mkdir(parents=True)
    (run / "networks.pt").write_bytes(b"the trained networks")
    spec = EvalConfig(noise=(0.1, 0.3), team_sizes=(1, 2), sets=4, episodes=10)
    assert partial_eval(run, spec, 0) == []  # no record yet
    save_partial_eval(run, spec, 0, [ROW, {"test": "transfer"}])  # a row without its setting
    assert partial_eval(run, spec, 0) == [ROW]
    assert partial_eval(run, dataclasses.replace(spec, episodes=20), 0) == []
    assert partial_eval(run, spec, 1) == []
    (run / "networks.pt").write_bytes(b"networks trained again")
    assert partial_eval(run, spec, 0) == []
    (run / "eval" / "partial.json").write_text("{not json")
    assert partial_eval(run, spec, 0) == []
