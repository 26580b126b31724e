"""The paper's claims as sweeps: each arm configures what it claims, on one protocol."""

from __future__ import annotations

import pytest
from omegaconf import OmegaConf

from conftest import compose_config
from procrl.config import Settings, build
from procrl.plant.protocol import EVAL_ALPHA
from procrl.plant.transforms import InputIncrementPenalty
from procrl.rl.pipeline import setup

# arm -> (network kind, d_y, d_a, reward alpha)
ARMS = {
    "baseline": ("recurrent", 2, 2, [0.01, 0.005]),
    "no_penalty": ("recurrent", 2, 2, []),
    "mlp": ("mlp", 2, 2, [0.01, 0.005]),
    "memoryless": ("recurrent", 0, 0, [0.01, 0.005]),
    "window5": ("recurrent", 5, 5, [0.01, 0.005]),
}
CLAIMS = {
    "claim_penalty": ["baseline", "no_penalty"],
    "claim_network": ["baseline", "mlp", "memoryless"],
    "claim_window": ["memoryless", "baseline", "window5"],
    "claims": ["baseline", "no_penalty", "mlp", "memoryless", "window5"],
}


@pytest.mark.parametrize("arm", sorted(ARMS))
def test_each_arm_sets_what_its_claim_varies_and_nothing_else(tmp_path, arm):
    cfg = compose_config(tmp_path, f"variant={arm}")
    kind, d_y, d_a, alpha = ARMS[arm]
    assert (build(cfg.network).kind, cfg.state.d_y, cfg.state.d_a) == (kind, d_y, d_a)
    assert list(cfg.reward.alpha) == alpha
    # the budget, plant and algorithm are the defaults for every arm
    default = compose_config(tmp_path)
    for key in ("train", "plant", "algo", "exploration", "setpoint"):
        assert cfg[key] == default[key], key


@pytest.mark.parametrize("claim", sorted(CLAIMS))
def test_each_claim_sweeps_its_arms_over_five_seeds(tmp_path, claim):
    cfg = compose_config(tmp_path, f"experiment={claim}", hydra=True)
    params = cfg.hydra.sweeper.params
    assert params.variant.split(",") == CLAIMS[claim]
    assert params.seed == "range(5)"
    # the shared claims budget (conf/experiment/claims_budget.yaml), and the algorithm
    # README's table was measured with; command-line overrides still win over it
    assert (cfg.network.hidden_size, cfg.train.total_frames) == (64, 30_000)
    assert (cfg.algo.lr_actor, cfg.algo.policy_average) == (1e-4, 0.0)
    # the claims are the paper's: its actor (u itself, which the memoryless arm's d_a = 0
    # can feed) on the nominal plant
    assert cfg.network.actor == "absolute"
    assert all(cfg.plant.randomize[k] is None for k in ("gain", "time_constant", "delay"))
    bigger = compose_config(tmp_path, f"experiment={claim}", "network.hidden_size=150")
    assert bigger.network.hidden_size == 150 and bigger.train.total_frames == 30_000


def penalty_alpha(env) -> list[float]:
    found = [t for t in env.transform if isinstance(t, InputIncrementPenalty)]
    return found[0].alpha.flatten().tolist() if found else []


@pytest.mark.parametrize("arm", ["baseline", "no_penalty"])
def test_arms_train_on_their_reward_and_are_scored_with_the_fixed_alpha(tmp_path, arm):
    cfg = compose_config(tmp_path, f"variant={arm}", "debug=smoke")
    s = setup(cfg, Settings.from_config(cfg))
    assert penalty_alpha(s.collector.env) == pytest.approx(ARMS[arm][3])
    for env, protocols in s.evaluator.protocol_envs:
        assert penalty_alpha(env) == pytest.approx(list(EVAL_ALPHA)), protocols
    s.collector.shutdown()


def test_td3_inherits_ddpgs_algo_settings_and_overrides_only_its_own(tmp_path):
    ddpg = OmegaConf.to_container(compose_config(tmp_path).algo)
    td3 = OmegaConf.to_container(compose_config(tmp_path, "algo=td3").algo)
    overridden = {"lr_actor", "policy_average", "loss"}
    assert set(td3) == set(ddpg)
    assert {k: td3[k] for k in set(td3) - overridden} == {
        k: ddpg[k] for k in set(ddpg) - overridden
    }
    assert (td3["lr_actor"], td3["policy_average"]) == (1e-4, 0.0)
    loss = td3["loss"]
    assert loss["_target_"] == "procrl.rl.losses.make_td3_loss"
    assert loss["policy_delay"] == 2
    for key in ("_partial_", "gamma", "tau"):  # DDPG's, inherited
        assert loss[key] == ddpg["loss"][key], key


@pytest.mark.parametrize("algo", ["ddpg", "td3"])
def test_each_packaged_algo_config_passes_the_settings_check(tmp_path, algo):
    settings = Settings.from_config(compose_config(tmp_path, f"algo={algo}"))
    assert settings.algo.batch_size == 64 and settings.algo.lr_critic == 1e-3


@pytest.mark.parametrize("recipe", ["full", "quick"])
def test_a_recipe_sets_the_recurrent_width_ddpgs_actor_rate_and_frames_and_nothing_else(
    tmp_path, recipe
):
    """recipe=full|quick: the LSTM's and GRU's width, DDPG's actor learning rate and
    train.total_frames (which the noise anneals over); the MLP and TD3 keep their own; the
    experiments measured with recipe=full name it, and the command line's recipe wins."""
    width, rate, frames = {"full": (150, 3e-4, 40_000), "quick": (64, 1e-3, 30_000)}[recipe]
    for network in ("lstm", "gru"):
        cfg = compose_config(tmp_path, f"recipe={recipe}", f"network={network}")
        assert cfg.network.hidden_size == width and cfg.algo.lr_actor == rate
        assert cfg.train.total_frames == frames
    other = compose_config(tmp_path, f"recipe={recipe}", "network=mlp", "algo=td3")
    assert (other.network.hidden_size, other.algo.lr_actor) == (256, 1e-4)
    for experiment in ("woodberry", "cstr", "robust"):
        measured = compose_config(tmp_path, f"experiment={experiment}")
        assert measured.network.hidden_size == 150 and measured.train.total_frames == 40_000
    chosen = compose_config(tmp_path, "experiment=woodberry", f"recipe={recipe}")
    assert chosen.network.hidden_size == width and chosen.algo.lr_actor == rate
