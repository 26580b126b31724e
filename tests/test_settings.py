"""The checked train, env and algo sections: types, ranges, relations, unknown keys."""

from __future__ import annotations

import re

import pytest
from omegaconf import OmegaConf

from conftest import compose_config
from procrl.config import AlgoSettings, EnvSettings, Settings, TrainSettings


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
        (TrainSettings, {"num_threads": 1.5}, "train.num_threads must be an integer"),
        (TrainSettings, {"baselines": "yes"}, "train.baselines must be true or false"),
        (EnvSettings, {"num_envs": True}, "env.num_envs must be an integer"),
        (EnvSettings, {"noise_std": -0.1}, "env.noise_std must be a finite number >= 0"),
        (
            EnvSettings,
            {"disturbance_size": float("inf")},
            "env.disturbance_size must be a finite number, got inf",
        ),
        (AlgoSettings, {"lr_actor": 0}, "algo.lr_actor must be a finite number > 0"),
        (AlgoSettings, {"policy_average": 1.0}, "algo.policy_average must be a number in [0, 1)"),
        (AlgoSettings, {"buffer_size": 10}, "algo.buffer_size = 10 must be at least"),
    ],
)
def test_a_bad_value_names_its_field_and_what_is_expected(tmp_path, section, values, message):
    cfg = compose_config(tmp_path)
    name = {TrainSettings: "train", EnvSettings: "env", AlgoSettings: "algo"}[section]
    fields = {**OmegaConf.to_container(cfg[name]), **values}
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
    cfg = compose_config(tmp_path, "~train.num_threads")
    with pytest.raises(ValueError, match=r"train\.num_threads is missing"):
        Settings.from_config(cfg)
