"""Task complexity dials, checked by hand: a heavy box (static friction), averaged pushes, the
paper's "training step" counted in agent decisions, and named layouts (SPEC §1, §2, §3)."""

import math

import pytest
import torch
from helpers import pose
from torchrl.envs.utils import check_env_specs

from sosrl.config import ConfigError
from sosrl.envs.box_pushing import BoxPushingConfig
from sosrl.envs.box_pushing.dynamics import BoxPushingParams, step_motion
from sosrl.envs.box_pushing.layouts import LAYOUTS, ROUTES
from sosrl.envs.registry import make_env
from sosrl.envs.step import Outcome
from sosrl.experiment import build, episode_env, in_env_steps, load_config, resolved
from sosrl.trainers.learner import build_learner

LEFT, RIGHT = 2, 5  # pushes along -x and +x of the box frame, no turn (SPEC §2 table)
QUARTER = 0  # region 1: along -y, turning +5°


def moved(actions: list[int], **cfg) -> tuple[float, float, float]:
    """Box-frame (dx, dy, degrees) of one step of the box at rest, heading 0."""
    config = BoxPushingConfig(**cfg)
    params = BoxPushingParams.from_config(config, "cpu", torch.float64, len(actions))
    end = step_motion(params, pose(300, 240, 0), torch.tensor([actions])).end()[0]
    return end[0].item() - 300, end[1].item() - 240, math.degrees(end[2].item())


@pytest.mark.parametrize(
    ("actions", "expected"),
    [
        ([LEFT, LEFT], (0.0, 0.0, 0.0)),  # two pushes' worth does not exceed k = 2
        ([LEFT] * 3, (-5.0, 0.0, 0.0)),  # three move it by one push's worth
        ([LEFT] * 4, (-10.0, 0.0, 0.0)),
        ([LEFT, LEFT, RIGHT, RIGHT], (0.0, 0.0, 0.0)),  # cancel before the threshold
        ([LEFT] * 4 + [RIGHT], (-5.0, 0.0, 0.0)),  # net three
        ([QUARTER] * 2, (0.0, 0.0, 0.0)),  # 10 px and 10°: neither exceeds two pushes' worth
        ([QUARTER] * 3, (0.0, -5.0, 5.0)),  # translation and turn each less two pushes
        ([0, 0, 1, 1, 1], (0.0, -15.0, 0.0)),  # turns cancel: +10° -15° → -5°, under 10°
    ],
)
def test_a_heavy_box_moves_by_what_the_net_push_exceeds(actions, expected):
    dx, dy, turn = moved(actions, push_threshold=2.0)
    assert (dx, dy, turn) == pytest.approx(expected, abs=1e-9)


def test_a_heavy_boxs_turn_is_brought_towards_zero_by_its_threshold():
    # Regions 2 and 5 (actions 1 and 4) turn -5° each with no net translation (SPEC §2).
    assert moved([1, 4, 1], push_threshold=1.0) == pytest.approx((0.0, -0.0, -10.0), abs=1e-9)
    assert moved([1, 4], push_threshold=2.0) == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)


def test_a_threshold_of_zero_is_the_papers_box():
    for actions in ([LEFT], [LEFT, QUARTER, 4], [0, 1, 2, 3, 4, 5]):
        assert moved(actions, push_threshold=0.0) == moved(actions)


@pytest.mark.parametrize("n", [1, 2, 5, 9])
def test_averaged_pushes_move_the_box_as_one_push_does(n):
    one = moved([QUARTER])
    assert moved([QUARTER] * n, push_scaling="mean") == pytest.approx(one, abs=1e-9)
    summed = moved([QUARTER] * n)
    assert summed[1] == pytest.approx(n * one[1], abs=1e-9)


@pytest.mark.parametrize("backend", ["torch", "pymunk"])
def test_averaged_impulses_give_the_box_one_agents_velocity(backend):
    def velocity(n: int, scaling: str) -> torch.Tensor:
        cfg = load_config(
            "self_assembly", [f"env.push_scaling={scaling}", f"env.backend={backend}"]
        ).env
        env = make_env("self_assembly", 1, n, cfg)
        env.reset()
        td = env.full_action_spec.zero()
        td["agents", "action"].fill_(2)  # every agent pushes region 3
        return env.step(td)["next", "info", "velocity"][0]  # (vx, vy, ω)

    one = velocity(1, "sum")
    assert torch.allclose(velocity(4, "mean"), one, atol=1e-6)
    assert not torch.allclose(velocity(4, "sum"), one, atol=1e-6)


def test_counting_agent_decisions_ends_a_five_agent_episode_at_100_env_steps():
    cfg = load_config("box_pushing", ["n_agents=5", "train.step_unit=agent", "env.max_steps=500"])
    assert episode_env(cfg).max_steps == 100
    assert episode_env(cfg, n_agents=3).max_steps == 167  # a transfer test's team of three
    assert in_env_steps(cfg.train.eps_steps, cfg) == 20_000  # ε anneals five times faster
    assert in_env_steps(cfg.train.target_update, cfg) == 40
    env_counted = load_config("box_pushing", ["n_agents=5", "env.max_steps=500"])
    assert episode_env(env_counted) is env_counted.env
    assert in_env_steps(100_000, env_counted) == 100_000


def test_a_learner_counting_agent_decisions_truncates_and_anneals_in_env_steps():
    overrides = ["n_agents=5", "train.runs=2", "env.obstacles=[]", "env.max_steps=50"]
    agent = build_learner(load_config("box_pushing", [*overrides, "train.step_unit=agent"]))
    env = build_learner(load_config("box_pushing", overrides))
    # torchrl's HardUpdate copies on every (interval + 1)-th call
    assert agent.target.value_network_update_interval + 1 == 40
    assert env.target.value_network_update_interval + 1 == 200
    assert agent.explore.annealing_num_steps == 20_000
    assert env.explore.annealing_num_steps == 100_000
    td = agent.env.reset()
    for step in range(1, 11):
        # Four pushes cancel (SPEC §2 table), one moves the box 5 px a step: no contact.
        td["agents", "action"] = torch.tensor([[2, 5, 1, 3, 2]] * 2)
        out = agent.env.step(td)
        td = out["next"]
        ended = out["next", "truncated"].reshape(-1)
        assert ended.all() == (step == 10), step  # ceil(50 / 5) = 10 env steps


AUTHORS_PRESETS = {"authors": "box_pushing_authors", "authors_wide": "box_pushing_authors_large"}


def play_route(layout: str, moves) -> int:
    """The outcome of a team of two playing ``moves`` in ``layout`` (0: still running), with
    the paper's box — or, for the authors' layouts, the authors' whole variant of each (their
    box in their funnel, the paper's box in their wider walls; see ROUTES)."""
    preset = AUTHORS_PRESETS.get(layout, "box_pushing")
    cfg = load_config(preset, [f"env.layout={layout}", "n_agents=2"])
    env = make_env("box_pushing", 1, 2, cfg.env)
    td = env.reset()
    for move in moves:
        td["agents", "action"] = torch.tensor([move])
        td = env.step(td)["next"]
        outcome = int(td["info", "outcome"][0])
        if outcome:
            return outcome
    return 0


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_every_named_layout_is_solvable_and_passes_the_envs_spec_check(layout):
    cfg = load_config("box_pushing", [f"env.layout={layout}"])
    assert cfg.env.obstacles == LAYOUTS[layout]["obstacles"]
    check_env_specs(make_env("box_pushing", 2, 3, cfg.env), seed=0)
    assert play_route(layout, ROUTES[layout]) == Outcome.SUCCESS
    assert cfg.env.largest_team() >= 10  # the paper's team sizes fit every layout


def test_the_gap_must_be_passed_turned_flat():
    straight = [(5, 5)] * 40  # upright, straight ahead
    assert play_route("gap", straight) == Outcome.COLLISION
    assert play_route("default", straight) == Outcome.COLLISION


def test_a_layouts_keys_can_be_adjusted_and_a_start_on_an_obstacle_is_refused():
    cfg = load_config("box_pushing", ["env.layout=gap", "env.goal_line_x=540"])
    assert cfg.env.goal_line_x == 540 and cfg.env.obstacles == LAYOUTS["gap"]["obstacles"]
    with pytest.raises(ConfigError, match=r"^env\.box_start: the box must start clear of"):
        load_config("box_pushing", ["env.layout=gap", "env.box_start=[330, 240, 90]"])
    with pytest.raises(ConfigError, match=r"^env\.layout: must be one of"):
        load_config("box_pushing", ["env.layout=maze"])
    saved = load_config("box_pushing", ["env.layout=rotated"])
    assert build(resolved(saved)) == saved  # a run's config.yaml reads back the same


def test_a_heavy_box_that_averaged_pushes_could_never_move_is_refused():
    with pytest.raises(ConfigError, match=r"^env\.push_threshold: must be below 1 with push_s"):
        load_config("box_pushing", ["env.push_threshold=1", "env.push_scaling=mean"])
    with pytest.raises(ConfigError, match=r"^env\.push_threshold: must be non-negative"):
        load_config("box_pushing", ["env.push_threshold=-1"])
    load_config("box_pushing", ["env.push_threshold=0.5", "env.push_scaling=mean"])
