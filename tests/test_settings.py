"""The checked train, env and algo sections: types, ranges, relations, unknown keys."""

from __future__ import annotations

import re

import pytest
from omegaconf import OmegaConf

from conftest import compose_config
from procrl.config import AlgoSettings, ConfigError, EnvSettings, Settings, TrainSettings


def test_the_default_config_gives_typed_settings(tmp_path):
    settings = Settings.from_config(compose_config(tmp_path))
    assert settings.train.total_frames == 40_000 and settings.train.progress is True
    assert settings.env.num_envs == 8 and settings.env.max_steps == 200
    assert settings.algo.batch_size == 64 and settings.algo.policy_average == 0.999
    assert settings.seed == 0


@pytest.mark.parametrize(
    ("section", "values", "message"),
    [
        (TrainSettings, {"total_frames": 0}, "train.total_frames must be an integer >= 1, got 0"),
        (TrainSettings, {"eval_every_frames": 1.5}, "train.eval_every_frames must be an integer"),
        (TrainSettings, {"baselines": "yes"}, "train.baselines must be true or false"),
        (EnvSettings, {"num_envs": True}, "env.num_envs must be an integer"),
        (EnvSettings, {"noise_std": -0.1}, "env.noise_std must be a finite number >= 0"),
        (
            EnvSettings,
            {"random_output_step": float("inf")},
            "env.random_output_step must be a finite number >= 0.0, got inf",
        ),
        (AlgoSettings, {"lr_actor": 0}, "algo.lr_actor must be a finite number > 0"),
        (AlgoSettings, {"policy_average": 1.0}, "algo.policy_average must be a number in [0, 1)"),
        (AlgoSettings, {"buffer_size": 10}, "algo.buffer_size = 10 must be at least"),
    ],
)
def test_a_bad_value_names_its_field_and_what_is_expected(tmp_path, section, values, message):
    cfg = compose_config(tmp_path)
    name = {TrainSettings: "train", EnvSettings: "env", AlgoSettings: "algo"}[section]
    fields = {**OmegaConf.to_container(cfg[name], resolve=True), **values}
    fields.pop("loss", None)
    with pytest.raises(ValueError, match=re.escape(message)):
        section(**fields)


def test_relations_between_sections_are_checked(tmp_path):
    with pytest.raises(ValueError, match="is less than one collector batch"):
        Settings.from_config(compose_config(tmp_path, "train.total_frames=100"))
    with pytest.raises(ValueError, match=r"must be a multiple of env\.num_envs = 3"):
        Settings.from_config(compose_config(tmp_path, "env.num_envs=3"))
    with pytest.raises(ValueError, match="seed must be an integer >= 0"):
        Settings.from_config(compose_config(tmp_path, "seed=-1"))


def test_a_key_this_procrl_does_not_have_is_named(tmp_path):
    cfg = compose_config(tmp_path, "+algo.n_steps=3")
    with pytest.raises(ValueError, match=r"algo.n_steps is not a setting of procrl .*lr_actor"):
        Settings.from_config(cfg)
    untyped = compose_dict(tmp_path)  # a config built by hand, not composed by hydra
    del untyped["train"]["progress"]
    with pytest.raises(ValueError, match=r"train\.progress is missing"):
        Settings.from_config(OmegaConf.create(untyped))


def compose_dict(tmp_path) -> dict:
    return OmegaConf.to_container(compose_config(tmp_path))


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ("train.total_frames=1.5", "train.total_frames"),
        ("state.d_a=two", "state.d_a"),
        ("plant.num=0.05", "plant.num"),
        ("plant.randomize.gain=1.2", "plant.randomize.gain"),
        ("network.hidden_size=wide", "network.hidden_size"),
        ("structure.trim_gain=fast", "structure.trim_gain"),
        ("exploration.sigma_init=[0.1]", "exploration.sigma_init"),
        ("setpoint.integer=maybe", "setpoint.integer"),
        ("logger.tensorboard=sometimes", "logger.tensorboard"),
        ("~train.progress", "train.progress"),
        ("algo.n_steps=3", "algo.n_steps"),
        ("network=mlp network.cell=gru", "network.cell"),
        ("structure=none structure.trim_gain=0.1", "structure.trim_gain"),
    ],
)
def test_the_schema_refuses_a_wrong_type_or_key_while_composing(tmp_path, override, key):
    """Every section is typed (procrl.schemas): hydra refuses the value before anything
    is built, and its message names the key."""
    from hydra.errors import ConfigCompositionException

    with pytest.raises(ConfigCompositionException) as refused:
        compose_config(tmp_path, *override.split())
    message = str(refused.value) + str(refused.value.__cause__ or "")
    assert key.split(".")[-1] in message


def test_a_run_config_is_typed_by_the_schema_when_it_is_read(tmp_path):
    from procrl.config import load_run_config

    cfg = compose_dict(tmp_path)
    path = tmp_path / "config.yaml"
    path.write_text(OmegaConf.to_yaml(cfg))
    assert OmegaConf.get_type(load_run_config(path).train).__name__ == "TrainSettings"
    cfg["train"]["total_frames"] = "many"
    path.write_text(OmegaConf.to_yaml(cfg))
    with pytest.raises(ConfigError, match=r"train\.total_frames"):
        load_run_config(path)


# what a run's config.yaml of procrl 0.15.0 held that procrl no longer has, as written
OLD_KEYS = {
    "recipe": {"hidden_size": 150, "lr_actor": 3e-4, "total_frames": 40_000},
    "train": {"figure_every_frames": 10_000, "num_threads": 1},
    "env": {"disturbance_size": 0.0, "disturbance_time": 100},
    "algo": {"policy_average_warmup": True},
    "exploration": {"annealing_frames": 40_000},
    "plant": {"randomize": {"lean": {"gain": 0.0, "time_constant": 0.0, "delay": 0.0}}},
    "network": {"kind": "recurrent", "cell": "lstm", "activation": "relu"},
}


def test_a_run_config_of_an_earlier_version_loads_without_the_keys_procrl_dropped(tmp_path):
    """A 0.15.0 run's config.yaml evaluates and resumes: the keys procrl no longer has
    are left out where they held what procrl now does; a value it no longer trains with
    is named (resume refuses it)."""
    from omegaconf import OmegaConf

    from procrl.config import build, load_run_config, retire
    from procrl.rl.checkpoint import ResumeError, resume_config
    from procrl.rl.networks import NetworkSpec

    cfg = OmegaConf.merge(OmegaConf.create(compose_dict(tmp_path)), OLD_KEYS)
    path = tmp_path / "config.yaml"
    path.write_text(OmegaConf.to_yaml(cfg))
    loaded = load_run_config(path)
    assert "recipe" not in loaded and "num_threads" not in loaded.train
    assert "lean" not in loaded.plant.randomize and "annealing_frames" not in loaded.exploration
    assert build(loaded.network) == NetworkSpec(hidden_size=150)
    assert retire(OmegaConf.load(path)) == []  # it trains on as it began
    changed = OmegaConf.merge(
        cfg,
        {
            "plant": {"randomize": {"gain": [0.8, 1.2], "lean": {"gain": -1.0}}},
            "exploration": {"annealing_frames": 20_000},
            "env": {"disturbance_size": 0.5},
        },
    )
    assert retire(changed.copy()) == [
        "env.disturbance_size=0.5",
        "exploration.annealing_frames=20000",
        "plant.randomize.lean={'gain': -1.0}",
    ]
    path.write_text(OmegaConf.to_yaml(changed))
    with pytest.raises(ResumeError, match=r"trained with env\.disturbance_size=0\.5, a setting"):
        resume_config(tmp_path)
    assert load_run_config(path).plant.randomize.gain == [0.8, 1.2]  # it still evaluates
    td3 = OmegaConf.merge(cfg, {"algo": {"policy_average": 0.0, "policy_average_warmup": False}})
    assert retire(td3) == []  # no average to warm up


def test_a_run_config_of_the_flat_package_names_todays_builders(tmp_path):
    """Run folders written when procrl was one flat package resume and evaluate: their
    ``_target_`` names are mapped to the subpackages."""
    from omegaconf import OmegaConf

    from conftest import compose_config
    from procrl.config import build, load_run_config
    from procrl.plant.build import make_plant
    from procrl.rl.networks import NetworkSpec

    cfg = compose_config(tmp_path, "debug=smoke")
    text = OmegaConf.to_yaml(cfg)
    moved = {  # today's module: the flat one
        "procrl.plant.spec": "procrl.plant",
        "procrl.plant.setpoints": "procrl.setpoints",
        "procrl.plant.structure": "procrl.structure",
        "procrl.rl.networks": "procrl.networks",
        "procrl.rl.losses": "procrl.losses",
        "procrl.rl.agents": "procrl.agents",
    }
    for module, flat in moved.items():
        assert f"_target_: {module}." in text, module
        text = text.replace(f"_target_: {module}.", f"_target_: {flat}.")
    (tmp_path / "config.yaml").write_text(text)
    loaded = load_run_config(tmp_path / "config.yaml")
    assert OmegaConf.to_yaml(loaded) == OmegaConf.to_yaml(cfg)
    assert make_plant(loaded.plant).den == (1.0, -0.86, 0.0, 0.0)
    assert isinstance(build(loaded.network), NetworkSpec)
