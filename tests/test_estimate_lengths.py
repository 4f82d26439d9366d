"""Tests priced from a smaller scale's networks (sosrl.studies.estimate.lengths): the worlds a
batch steps as its episodes end, as `play` steps them; a setting's sample; an estimate whose
tests rest on the smaller scale's networks, and the bound where it has none."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch
import yaml
from helpers import EASY_STUDY_LAYOUT

from sosrl.bench.calibration import TestTiming, TrainingTiming, time_test_batch
from sosrl.envs import BoxPushingEnv
from sosrl.experiment import load_config
from sosrl.modules.policy import q_net_for_env
from sosrl.modules.saving import save_networks
from sosrl.rollouts.episode import play
from sosrl.rollouts.protocol import greedy_batch
from sosrl.rollouts.transfer import TransferBatch
from sosrl.rundir.layout import write_config
from sosrl.studies.config import load_study, plan
from sosrl.studies.estimate import Calibrator, estimate_study
from sosrl.studies.estimate.lengths import (
    SAMPLE_WORLDS,
    sample_lengths,
    sample_of,
    stepped_worlds,
    stepping_seconds,
)
from sosrl.studies.estimate.table import format_estimate
from sosrl.trainers.episodes import EpisodeLog


def test_a_batch_steps_all_its_worlds_until_half_have_ended_then_the_open_ones():
    # Half the episodes end at step 10: from step 11 on, the 64 open worlds alone.
    assert stepped_worlds(np.array([10, 10, 200, 200]), 128) == [(10, 128), (190, 64)]
    # 3 of 4 end at step 5 (192 of 256 worlds), the rest at 50.
    assert stepped_worlds(np.array([5, 5, 5, 50]), 256) == [(5, 256), (45, 64)]
    # An env of fewer than 64 worlds is never made smaller, nor one whose worlds cannot be
    # copied (pymunk's).
    assert stepped_worlds(np.array([10, 10, 200, 200]), 32) == [(200, 32)]
    assert stepped_worlds(np.array([10, 10, 200, 200]), 128, compacts=False) == [(200, 128)]
    # Each step at its worlds' cost, linear between one world's (1 s) and all worlds' (2 s).
    assert stepping_seconds([(10, 128), (190, 64)], 2.0, 1.0) == pytest.approx(
        10 * 2.0 + 190 * (1.0 + 63 / 127)
    )


def test_the_worlds_stepped_are_the_worlds_play_steps(monkeypatch):
    # Random networks at noise 0.5 end their episodes at many different steps.
    env = BoxPushingEnv(num_envs=300, n_agents=3, seed=4)
    net = q_net_for_env(env, [16], seeds=list(range(300)))
    widths = []
    step = BoxPushingEnv.step

    def counting(self, td):
        widths.append(td.batch_size[0])
        return step(self, td)

    monkeypatch.setattr(BoxPushingEnv, "step", counting)
    result = play(env, net, 80, noise=0.5, generator=torch.Generator().manual_seed(0))
    played: list[tuple[int, int]] = []
    for w in widths:  # run-length encoded, as stepped_worlds gives them
        if played and played[-1][1] == w:
            played[-1] = (played[-1][0] + 1, w)
        else:
            played.append((1, w))
    assert len(played) > 2  # the batch was made smaller more than once
    assert stepped_worlds(result.length.numpy(), 300) == played


def _batch(sets: int, episodes: int = 500) -> TransferBatch:
    cfg = load_config("box_pushing", ["n_agents=2", *_layout()])
    return TransferBatch(0.3, 2, cfg.env, 40, 0, sets, episodes)


def _layout() -> list[str]:
    return [f"{k}={json.dumps(v)}" for k, v in EASY_STUDY_LAYOUT.items()]


def test_a_settings_sample_spreads_over_the_smaller_scales_runs_and_is_drawn_the_same_every_time():
    # The same sample for every batch of a setting, however its sets are split into batches.
    for batch in (
        _batch(50),
        _batch(2),
        TransferBatch(0.3, 2, _batch(1).env_config, 40, 2, 4, 500),
    ):
        assert (sample_of(batch, 48).first, sample_of(batch, 48).stop) == (0, 48)
        assert sample_of(batch, 48).episodes == 3 and sample_of(batch, 500).stop == SAMPLE_WORLDS
    env = BoxPushingEnv(num_envs=3, n_agents=2, config=_batch(1).env_config)
    net = q_net_for_env(env, [16], seeds=[1, 2, 3])
    first = sample_lengths("box_pushing", net, _batch(50))
    assert first.shape == (3 * 43,) and SAMPLE_WORLDS <= len(first)
    assert 1 <= first.min() and first.max() <= 40
    assert np.array_equal(first, sample_lengths("box_pushing", net, _batch(2)))


class TestSteps(Calibrator):
    """Calibrations of known seconds: trainings as in test_estimate_spread, a test step of W
    worlds 1 ms + 0.01 ms · W, nothing to build or reset."""

    __test__ = False

    def _train(self, configs, compile=False):
        runs = sum(c.train.runs for c in configs)
        lengths, endings = (20.0,) * len(configs), ({"collision": 1.0},) * len(configs)
        return TrainingTiming(1e-3 + 1e-4 * runs, 2e-4 * runs, 1.0, 0.0, lengths, endings)

    def test(self, task, env_cfg, worlds, agents, hidden, noise, device):
        return TestTiming(1e-3 + 1e-5 * worlds, 0.0, 0.0, torch.zeros(2, 3))


def _study(tmp_path):
    source = tmp_path / "lengths.yaml"
    study = {
        "name": "lengths",
        "base": "box_pushing",
        "grid": {"n_agents": [2]},
        "overrides": {**EASY_STUDY_LAYOUT, "train.runs": 4, "train.episodes": 100},
        "eval": {"noise": [0.1, 0.5], "team_sizes": [1, 2], "sets": 4, "episodes": 50},
    }
    source.write_text(yaml.safe_dump(study))
    return load_study(str(source))


def _medium_cell(out, cfg):
    """The cell trained at medium: its episode log, config and (untrained) networks."""
    medium = out / "lengths-medium" / "cells" / "n_agents=2"
    medium.mkdir(parents=True)
    write_config(cfg, medium)
    log = EpisodeLog(cfg.train.runs, cfg.train.episodes, ())
    log.lengths[:, :5], log.count[:] = 20, 5
    log.save(medium / "episodes.npz")
    (medium / "summary.json").write_text(json.dumps({}))
    env = BoxPushingEnv(num_envs=cfg.train.runs, n_agents=2, config=cfg.env)
    net = q_net_for_env(env, cfg.train.hidden, seeds=range(cfg.train.runs))
    save_networks(net, medium / "networks.pt", {"task": "box_pushing"})
    return medium


def test_a_cells_tests_are_priced_by_its_smaller_scales_networks_where_it_has_them(tmp_path):
    study, out = _study(tmp_path), tmp_path / "out"
    bound = estimate_study(study, "quick", [], out, calibrator=TestSteps())
    cfg = plan(study, "quick", [])[0].config  # the networks the quick cell's tests deploy
    medium = _medium_cell(out, cfg)
    sampled = estimate_study(study, "quick", [], out, calibrator=(cal := TestSteps()))

    (plain,), (cell,) = bound.trainings[0].cells, sampled.trainings[0].cells
    assert plain.eval_from is None and cell.eval_from == medium
    assert len(cal.samples) == 4  # one sample a setting: 2 noise levels × 2 team sizes
    worlds = 4 * 50  # every setting one batch of 4 sets × 50 episodes
    expected = sum(
        stepping_seconds(stepped_worlds(lengths, worlds), 1e-3 + 1e-5 * worlds, 1e-3 + 1e-5)
        for lengths in cal.samples.values()
    )
    greedy = greedy_batch(cfg).max_steps * (1e-3 + 1e-5 * cfg.train.runs)  # not sampled
    assert cell.eval_s == pytest.approx(greedy + expected)
    assert cell.eval_s < plain.eval_s == pytest.approx(cell.eval_most_s)
    text = format_estimate(sampled)
    assert "networks of the same cell" in text and "an upper bound" not in text
    assert "an upper bound" in format_estimate(bound)


def test_a_smaller_scales_networks_of_other_sizes_leave_the_tests_at_the_bound(tmp_path):
    study, out = _study(tmp_path), tmp_path / "out"
    cfg = plan(study, "quick", [])[0].config
    _medium_cell(out, dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, hidden=(8,))))
    (cell,) = estimate_study(study, "quick", [], out, calibrator=TestSteps()).trainings[0].cells
    assert cell.spread is not None  # its training is priced by the medium log all the same
    assert cell.eval_from is None and cell.eval_s == pytest.approx(cell.eval_most_s)


@pytest.mark.parametrize(
    ("preset", "overrides", "compacts"),
    [
        ("box_pushing", ["n_agents=2"], True),
        ("self_assembly_quick", ["env.backend=pymunk"], False),  # its worlds cannot be copied
    ],
)
def test_a_test_batchs_timing_says_whether_play_steps_only_its_open_worlds(
    preset, overrides, compacts
):
    cfg = load_config(preset, overrides)
    timing = time_test_batch(
        cfg.task, cfg.env, 2, cfg.n_agents, [8], 0.0, "cpu", steps=2, seconds=0.0
    )
    assert timing.compacts is compacts
