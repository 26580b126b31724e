"""procrl's own message for an override of a key the config does not have."""

from __future__ import annotations

import pytest

from procrl.cli import override_problem


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["netwrk.hidden_size=64"], "did you mean 'network.hidden_size'?"),
        (["seed=1", "algo.lr_actr=1e-3"], "did you mean 'algo.lr_actor'?"),
        (["-m", "seed=0,1", "trian.total_frames=5"], "did you mean 'train.total_frames'?"),
        (["algo=td3", "algo.loss.policy_dely=3"], "did you mean 'algo.loss.policy_delay'?"),
        (
            ["network=lstmm"],
            "network=lstmm is not an option of network: available options in 'network': "
            "gru, lstm, mlp",
        ),
        # a key of another option of the group: name that option
        (["setpoint.changes=2"], "a key of setpoint=steps, not of setpoint=paper"),
        (["network=mlp", "network.cell=gru"], "a key of network=gru, not of network=mlp"),
        (["structure=none", "structure.trim_gain=0.1"], "not of structure=none"),
        # the structure's settings beyond the default's: its full option
        (
            ["structure.mismatch_channel=true"],
            "a key of structure=internal_model_full, not of structure=internal_model",
        ),
        (["structure.training_trim_band=0.02"], "choose structure=internal_model_full"),
        (["network.kind=mlp"], "a key of network=mlp, not of network=lstm"),
        # a key the config no longer has: what replaces it
        (["recipe.hidden_size=64"], "the recipe sets network.hidden_size: set that"),
        (["recipe.total_frames=100"], "the recipe sets train.total_frames"),
        (["exploration.annealing_frames=100"], "anneals over the run's train.total_frames"),
        (["train.num_threads=2"], "one torch thread"),
        (["train.figure_every_frames=100"], "every tenth evaluation"),
        (["algo.policy_average_warmup=false"], "always warms its decay up"),
        (["env.disturbance_size=0.5"], "env.random_output_step"),
        (["plant.randomize.lean.gain=-1"], "uniform over each range of plant.randomize"),
        (["network.activation=tanh"], "ReLU"),
    ],
)
def test_a_mistyped_key_or_option_is_named_with_the_closest_one(args, message):
    found = override_problem("config", args)
    assert found is not None and message in found


@pytest.mark.parametrize(
    "args",
    [
        [],
        ["seed=3", "network.hidden_size=64", "plant.num=[0.1]"],
        ["algo=td3", "algo.loss.policy_delay=3"],  # a key of the chosen group option
        ["+algo.extra=1", "~train.progress", "hydra.run.dir=/tmp/x", "hydra/launcher=joblib"],
        ["-m", "seed=0,1,2", "'reward.alpha=[0.01,0.005],[]'".strip("'")],
        ["hparams_search=optuna", "hydra.sweeper.n_trials=3"],
        ["experiment=paper", "reward.alpha=[]"],
        # the structure's other keys: its full option, or a config whose defaults name them
        ["structure=internal_model_full", "structure.trim_rest_gain=0.05"],
        ["experiment=robust", "structure.trim_rest_gain=0.05"],
        ["experiment=cstr", "structure.model=linearised", "structure.training_trim_band=0.1"],
        ["network=gru", "network.cell=gru"],
    ],
)
def test_overrides_of_existing_keys_pass(args):
    assert override_problem("config", args) is None


def test_the_evaluation_config_is_checked_too():
    import procrl.reports.evaluate  # noqa: F401  (registers the protocol group)

    assert override_problem("evaluate", ["run=x", "protocol.noise_std=0.1"]) is None
    found = override_problem("evaluate", ["run=x", "protocol.nois_std=0.1"])
    assert found is not None and "did you mean 'protocol.noise_std'?" in found
