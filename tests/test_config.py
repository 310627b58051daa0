"""load_config: merging, overrides and every kind of bad input, with the error text checked."""
import pytest
import yaml

from hmasar_ti import ConfigError, load_config
from hmasar_ti.config import DEFAULT_CONFIG, lookup


def test_defaults_and_overrides_merge():
    cfg = load_config(None, ["env.num_agents=4", "env.view_radius=5", "reward.explore_weight=2"])
    assert cfg.env.num_agents == 4 and cfg.env.view_radius == 5
    assert cfg.reward.explore_weight == 2.0 and isinstance(cfg.reward.explore_weight, float)
    assert cfg.env.max_steps == 250 and cfg["env"]["scenario"] == "alpha"


def test_yaml_files_merge_in_order(tmp_path):
    a = tmp_path / "a.yaml"
    b = tmp_path / "b.yaml"
    a.write_text("env:\n  num_agents: 3\n  scenario: beta\n")
    b.write_text("env:\n  num_agents: 5\n")
    cfg = load_config([a, b], ["env.max_steps=40"])
    assert (cfg.env.num_agents, cfg.env.scenario, cfg.env.max_steps) == (5, "beta", 40)


def test_every_default_key_has_a_comment():
    for line in DEFAULT_CONFIG.read_text().splitlines():
        if ":" in line and not line.strip().startswith("#") and not line.rstrip().endswith(":"):
            assert "#" in line, f"key without a comment in default.yaml: {line!r}"


@pytest.mark.parametrize("override,pattern", [
    ("env.num_agnts=2", r"unknown config key 'env.num_agnts'.*did you mean 'env.num_agents'"),
    ("rewrd.find_reward=1", r"unknown config key 'rewrd'.*did you mean 'reward'"),
    ("env.num_agents=0", r"'env.num_agents' has value 0.*integer in \[1, 8\]"),
    ("env.num_agents=two", r"'env.num_agents'.*value 'two' of type str; expected int"),
    ("env.view_radius=0", r"'env.view_radius' has value 0"),
    ("env.view_radius=[4, 0]", r"'env.view_radius' has value \[4, 0\]"),
    ("env.map_size=512", r"'env.map_size' has value 512.*\[4, 256\]"),
    ("env.max_steps=0", r"'env.max_steps' has value 0"),
    ("env.beta_spawn=1.5", r"'env.beta_spawn' has value 1.5.*probability in \[0, 1\]"),
    ("env.beta_spawn=-0.1", r"'env.beta_spawn' has value -0.1.*probability"),
    ("algo.lr=.nan", r"'algo.lr' has value nan.*a finite number"),
    ("eval.temperature=.nan", r"'eval.temperature' has value nan.*a finite number"),
    ("env.start_radius=.inf", r"'env.start_radius' has value inf.*a finite number >= 0.0"),
    ("env.beta_spawn=.nan", r"'env.beta_spawn' has value nan.*probability"),
    ("env.collision=bounce", r"'env.collision' has value 'bounce'.*one of forbid, reset"),
    ("env.shared_map=false", r"'env.shared_map'.*not implemented"),
    ("device=tpu", r"'device' has value 'tpu'.*auto, cpu, cuda"),
    ("env=3", r"'env'.*must be a mapping"),
    ("env.num_agents", r"must look like dotted.key=value"),
])
def test_bad_overrides_name_key_and_value(override, pattern):
    with pytest.raises(ConfigError, match=pattern):
        load_config(None, [override])


def test_bad_files_are_named(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("env: [1, 2\n")
    with pytest.raises(ConfigError, match=r"bad.yaml is not valid YAML"):
        load_config(bad)
    typo = tmp_path / "typo.yaml"
    typo.write_text(yaml.safe_dump({"env": {"scenaro": "beta"}}))
    with pytest.raises(ConfigError, match=r"unknown config key 'env.scenaro' in .*typo.yaml.*'env.scenario'"):
        load_config(typo)
    listing = tmp_path / "list.yaml"
    listing.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="must hold a mapping"):
        load_config(listing)


def test_flat_algo_keys_of_a_saved_config_read_in_their_families(tmp_path, capsys):
    """A config saved before the algorithm keys were grouped (a run's config.yaml, a checkpoint's
    config) reads with every value under its family's key; an override with an old name is an error
    that names the new one; a source giving an old name and its new one two values is an error."""
    from hmasar_ti.checkpoint import load_checkpoint, save_checkpoint
    from hmasar_ti.config import MOVED_KEYS, move_renamed
    flat = tmp_path / "flat.yaml"
    flat.write_text("algo:\n  name: masac\n  ppo_epochs: 3\n  tau: 0.01\n  init_from: runs/x/last.pt\n"
                    "  init_team_size: any\n  imitation_buffer: 64\n  goal_imitation_iterations: 7\n  lr: 1.0e-3\n")
    cfg = load_config(flat)
    assert (cfg.algo.ppo.epochs, cfg.algo.sac.tau, cfg.algo.warm_start.init_from) == (3, 0.01, "runs/x/last.pt")
    assert (cfg.algo.warm_start.team_size, cfg.algo.imitation.buffer, cfg.algo.goal.imitation_iterations) == \
        ("any", 64, 7)
    assert cfg.algo.lr == 1.0e-3 and "ppo_epochs" not in cfg.to_dict()["algo"]
    assert "algo.ppo_epochs -> algo.ppo.epochs" in capsys.readouterr().err
    # every old name has a new one that exists in the defaults, and no two old names share one
    defaults = load_config(None).to_dict()
    assert len(set(MOVED_KEYS.values())) == len(MOVED_KEYS)
    for old, new in MOVED_KEYS.items():
        assert lookup(defaults, new) is not None and lookup(defaults, old, None) is None, (old, new)
    with pytest.raises(ConfigError, match=r"override 'algo.clip=0.1': config key 'algo.clip' is now 'algo.ppo.clip'"):
        load_config(None, ["algo.clip=0.1"])
    with pytest.raises(ConfigError, match=r"sets 'algo.tau' = 0.01 and its new name 'algo.sac.tau' = 0.02"):
        move_renamed({"algo": {"tau": 0.01, "sac": {"tau": 0.02}}}, "both.yaml")
    assert move_renamed({"algo": {"tau": 0.01, "sac": {"tau": 0.01}}}, "x") == {"algo": {"sac": {"tau": 0.01}}}
    # a checkpoint's config is read in the new layout as it is loaded
    save_checkpoint(tmp_path / "old.pt", {"kind": "model", "algo": "hct", "config": {"algo": {"clip": 0.3}}})
    assert load_checkpoint(tmp_path / "old.pt")["config"] == {"algo": {"ppo": {"clip": 0.3}}}


def test_retired_keys_name_what_replaced_them(tmp_path):
    """A key that no longer exists: dropped where it holds a value of no effect (a run's config.yaml
    from before), a clear error naming its replacement otherwise."""
    from hmasar_ti.config import drop_retired
    old = tmp_path / "old.yaml"
    old.write_text("algo:\n  num_minibatches: 1\n  minibatch_size: 0\n  kickstart_coef: 0.0\n  kickstart_decay: 0\n")
    cfg = load_config(old)
    assert cfg.algo.minibatch_size == 0 and "num_minibatches" not in cfg.to_dict()["algo"]
    four = tmp_path / "four.yaml"
    four.write_text("algo:\n  num_minibatches: 4\n")
    with pytest.raises(ConfigError, match=r"'algo.num_minibatches' = 4 in .*four.yaml no longer exists: .*"
                                          r"algo.minibatch_size"):
        load_config(four)
    with pytest.raises(ConfigError, match=r"override 'algo.num_minibatches=1'.*no longer exists.*minibatch_size"):
        load_config(None, ["algo.num_minibatches=1"])
    with pytest.raises(ConfigError, match=r"'algo.kickstart_coef' = 2.0 in a checkpoint no longer exists: kickstarting.* was retired"):
        drop_retired({"algo": {"kickstart_coef": 2.0}}, "a checkpoint")
    # num_minibatches had no effect beside a minibatch_size > 0
    assert drop_retired({"algo": {"num_minibatches": 8, "minibatch_size": 512}}, "x") == {"algo": {"minibatch_size": 512}}
