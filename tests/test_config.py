import pytest

from sosrl.config import ConfigError, apply_overrides, from_dict, parse_override, to_dict
from sosrl.envs.box_pushing import BoxPushingConfig
from sosrl.errors import ArtifactError
from sosrl.experiment import build, load_config, presets, resolved


def test_defaults_are_the_spec_values():
    cfg = BoxPushingConfig()
    assert cfg.world_size == (600.0, 480.0)
    assert cfg.box_size == (225.0, 90.0)
    assert cfg.weights == (0.6, 0.1, 0.1, 0.2)
    assert cfg.max_steps == 500 and cfg.substeps == 5 and cfg.w_f == 1.0
    assert cfg.observation_size == 9


def test_paper_preset_matches_the_defaults():
    cfg = load_config("box_pushing")
    assert cfg.task == "box_pushing" and cfg.n_agents == 5
    assert cfg.env == BoxPushingConfig()
    assert "box_pushing" in presets()


@pytest.mark.parametrize("task", ["box_pushing", "self_assembly"])
def test_keys_left_out_take_the_tasks_paper_values(task):
    paper = load_config(task)  # the preset spells out the paper's values (SPEC §1)
    bare = build({"task": task})
    assert bare.train == paper.train and bare.env == paper.env
    assert build({"task": "self_assembly"}).train.hidden == (64, 128)
    assert build({"task": task, "train": {"hidden": [8]}}).train.hidden == (8,)  # given: kept


def test_self_assembly_must_start_clear_of_the_target():
    with pytest.raises(
        ConfigError, match=r"^env\.box_start: the box must start clear of the target"
    ):
        load_config("self_assembly", ["env.box_start=[455, 400, 90]"])  # the goal pose: touching
    assert load_config("self_assembly", ["env.box_start=[380, 400, 90]"]).env.box_start[0] == 380


def test_unknown_key_is_rejected_with_its_dotted_name():
    with pytest.raises(ConfigError, match=r"env\.substep: unknown key"):
        load_config("box_pushing", ["env.substep=3"])
    with pytest.raises(ConfigError, match=r"^colour: unknown key"):
        build({"colour": "red"})


@pytest.mark.parametrize(
    ("override", "field"),
    [
        ("env.substeps=0", "env.substeps"),
        ("env.substeps=2.5", "env.substeps"),
        ("env.max_steps=-1", "env.max_steps"),
        ("env.w_f=abc", "env.w_f"),
        ("env.weights=[1, 2]", "env.weights"),
        ("env.goal=[700, 240]", "env.goal"),
        ("env.box_start=[330, 240, 0]", "env.box_start"),
        ("env.obstacles=[[10, 10, -1]]", "env.obstacles[0]"),
        ("env.distance_input=maybe", "env.distance_input"),
        ("n_agents=0", "n_agents"),
        ("task=sorting", "task"),
        ("task=[1]", "task"),
        ("train.device=cudafoo", "train.device"),
        ("train.device=gpu", "train.device"),
        ("train.eval_every=-1", "train.eval_every"),
        ("train.eval_noise=2", "train.eval_noise"),
        ("train.eval_sets=0", "train.eval_sets"),
        ("train.eval_episodes=0", "train.eval_episodes"),
        ("train.eval_team_sizes=[2, 0]", "train.eval_team_sizes"),
        ("train.runs=1e2", "train.runs"),
    ],
)
def test_bad_values_name_the_field_and_value(override, field):
    with pytest.raises(ConfigError) as err:
        load_config("box_pushing", [override])
    assert str(err.value).startswith(f"{field}:")
    assert "got" in str(err.value)


def test_overrides_are_parsed_as_yaml_and_applied():
    assert parse_override("env.w_f=10") == (["env", "w_f"], 10)
    assert parse_override("env.obstacles=[]") == (["env", "obstacles"], [])
    cfg = load_config("box_pushing", ["n_agents=3", "env.w_f=0.1", "env.obstacles=[]"])
    assert cfg.n_agents == 3 and cfg.env.w_f == 0.1 and cfg.env.obstacles == ()
    with pytest.raises(ConfigError, match=r"key\.sub=value"):
        apply_overrides({}, ["novalue"])


def test_exponents_without_a_dot_are_numbers(tmp_path):
    # YAML 1.1 (PyYAML's) reads `1e-3` as a string; YAML 1.2 and every user read it as 0.001.
    assert parse_override("train.lr=1e-3") == (["train", "lr"], 0.001)
    assert parse_override("x=[2E3, -1.5e+2, 1e]") == (["x"], [2000.0, -150.0, "1e"])
    path = tmp_path / "c.yaml"
    path.write_text("train:\n  lr: 5e-4\n  eps_end: 1.0e-2\n")
    cfg = load_config(str(path), ["env.w_f=1e1"])
    assert (cfg.train.lr, cfg.train.eps_end, cfg.env.w_f) == (5e-4, 0.01, 10.0)


def test_resolved_config_round_trips():
    cfg = load_config("box_pushing", ["env.substeps=7", "env.distance_input=true"])
    again = build(resolved(cfg))
    assert again == cfg
    assert to_dict(cfg.env)["substeps"] == 7


def test_a_run_directorys_config_reads_back_the_same(tmp_path):
    from sosrl.rundir import write_config

    # Strings that look like exponents are quoted when written, so they stay strings.
    cfg = load_config("box_pushing", ["train.name='1e3'", "train.out_dir='5E2'", "train.lr=1e-4"])
    assert (cfg.train.name, cfg.train.out_dir) == ("1e3", "5E2")
    write_config(cfg, tmp_path)
    assert load_config(str(tmp_path / "config.yaml")) == cfg


def test_yaml_file_source(tmp_path):
    path = tmp_path / "mine.yaml"
    path.write_text("task: box_pushing\nn_agents: 2\nenv:\n  max_steps: 50\n")
    cfg = load_config(str(path))
    assert cfg.n_agents == 2 and cfg.env.max_steps == 50
    with pytest.raises(ConfigError, match="no such config file"):
        load_config(str(tmp_path / "missing.yaml"))
    bad = tmp_path / "bad.yaml"
    bad.write_text("- a list\n")
    with pytest.raises(ArtifactError, match=r"bad\.yaml: must hold a mapping"):
        load_config(str(bad))


def test_from_dict_rejects_non_mappings_and_accepts_ints_for_floats():
    cfg = from_dict(BoxPushingConfig, {"w_f": 2, "goal": [500, 200]})
    assert isinstance(cfg.w_f, float) and cfg.goal == (500.0, 200.0)
    with pytest.raises(ConfigError, match="expected a mapping"):
        from_dict(BoxPushingConfig, [1, 2], prefix="env")
    with pytest.raises(ConfigError, match="true or false"):
        from_dict(BoxPushingConfig, {"distance_input": 1})


def test_a_yaml_key_given_twice_is_refused_naming_the_file_and_lines(tmp_path):
    path = tmp_path / "twice.yaml"
    path.write_text("n_agents: 2\ntrain:\n  lr: 0.1\n  runs: 4\n  lr: 0.2\n")
    with pytest.raises(
        ArtifactError, match=r"twice\.yaml: .*'lr' appears twice \(line 3 and line 5\)"
    ):
        load_config(str(path))
    path.write_text("{a: 1, a: 2}\n")
    with pytest.raises(ArtifactError, match="'a' appears twice"):
        load_config(str(path))


def test_a_required_field_left_out_is_named():
    from sosrl.studies.config import StudyConfig

    with pytest.raises(ConfigError, match=r"^name: is required and missing"):
        from_dict(StudyConfig, {"grid": {"n_agents": [1]}})


@pytest.mark.parametrize(
    ("overrides", "largest"),
    [
        ([], 288),  # the nearest wall is 85 px from the box: (85 / 5)² = 289 > N
        (["env.push_distance=10"], 72),  # (85 / 10)² = 72.25
        (["env.push_distance=17"], 24),  # (85 / 17)² = 25 exactly: 25 is refused
    ],
)
def test_a_team_larger_than_the_layout_holds_is_refused(overrides, largest):
    assert load_config("box_pushing", overrides).env.largest_team() == largest
    load_config("box_pushing", [*overrides, f"n_agents={largest}"])
    with pytest.raises(ConfigError, match=f"^n_agents: this layout holds at most {largest} agents"):
        load_config("box_pushing", [*overrides, f"n_agents={largest + 1}"])


def test_rules_across_fields_are_checked_when_the_config_is_built():
    with pytest.raises(ConfigError, match=r"^train\.eps_end: must not exceed eps_init"):
        load_config("box_pushing", ["train.eps_init=0.1", "train.eps_end=0.5"])
    with pytest.raises(ConfigError, match=r"^env\.goal: must lie ahead of the box"):
        load_config("box_pushing", ["env.goal=[50, 240]"])
    cfg = load_config("self_assembly")
    assert cfg.env.largest_team() > 40  # the paper's largest team fits


def test_yaml_merge_keys_may_be_overridden_but_written_keys_not_repeated():
    from sosrl.config import read_yaml

    assert read_yaml("x: &x {a: 1, b: 2}\ny: {<<: *x, b: 3}\n")["y"] == {"a": 1, "b": 3}


def test_a_saved_config_takes_another_layout_whole():
    from sosrl.config import dump_yaml
    from sosrl.envs.box_pushing.layouts import LAYOUTS

    saved = resolved(load_config("box_pushing", ["env.goal_line_x=500"]))
    assert "obstacles" not in saved["env"] and saved["env"]["goal_line_x"] == 500
    assert build(saved) == load_config("box_pushing", ["env.goal_line_x=500"])
    again = build(apply_overrides(read_yaml_text(dump_yaml(saved)), ["env.layout=gap"]))
    assert again.env.obstacles == LAYOUTS["gap"]["obstacles"] and again.env.goal_line_x == 500


def read_yaml_text(text):
    from sosrl.config import read_yaml

    return read_yaml(text)
