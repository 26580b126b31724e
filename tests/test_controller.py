"""The Controller: its window and history as training built them, and bad files."""

from __future__ import annotations

import copy
import dataclasses

import pytest
import torch
from tensordict.nn import TensorDictModule

from conftest import PAPER
from procrl import Controller
from procrl.baselines.pi import PIController
from procrl.files import BEST_FILE
from procrl.plant.env import make_eval_env
from procrl.plant.lti import PlantSpec
from procrl.plant.structure import StructureSpec, make_internal_model
from procrl.plant.transforms import policy_keys
from procrl.rl.networks import Dims, NetworkSpec

DIMS = Dims(window=3, n_features=2, d_a=2, n_u=1, u_min=-10.0, u_max=30.0, y_scale=5.0)
SPEC = NetworkSpec(hidden_size=8, actor="velocity")
ABSOLUTE = dataclasses.replace(SPEC, actor="absolute")  # the paper's
ACTORS = {"velocity": SPEC, "absolute": ABSOLUTE}


class Recorder(torch.nn.Module):
    """An 'actor' that records what it is given and returns a known input."""

    def __init__(self) -> None:
        super().__init__()
        self.calls: list[list[torch.Tensor]] = []

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        self.calls.append([x.clone() for x in inputs])
        return torch.full((1, 1), 10.0 * len(self.calls))  # 10, 20, 30 (then clipped), …


# what the window holds before the episode start: the loop at rest at zero (velocity,
# whose first proportional move is k_p (e_0 - e_{-1}) with e_{-1} = 0), or the first
# sample repeated (the paper's actor, as CatFrames(padding="same"))
BEFORE_START = {
    "velocity": lambda sample: [0.0, 0.0],
    "absolute": lambda sample: sample,
}


@pytest.mark.parametrize("actor_name", sorted(ACTORS))
def test_step_builds_the_window_and_the_input_history_as_the_env_does(actor_name):
    actor, before = Recorder(), BEFORE_START[actor_name]
    ctrl = Controller(actor, ACTORS[actor_name], DIMS)
    u = [ctrl.step(y=y, setpoint=2.0) for y in (0.0, 0.5, 1.0, 1.5)]
    assert u == [10.0, 20.0, 30.0, 30.0]  # the fourth (40) is clipped to u_max
    window, history = actor.calls[0]
    assert window.tolist() == [[before([0.0, 2.0])] * 2 + [[0.0, 2.0]]]
    assert history.tolist() == [[[0.0], [0.0]]]  # u_{<0} = 0
    window, _ = actor.calls[1]
    assert window.tolist() == [[before([0.0, 2.0]), [0.0, 2.0], [0.5, 1.5]]]
    window, history = actor.calls[3]
    assert window.tolist() == [[[0.5, 1.5], [1.0, 1.0], [1.5, 0.5]]]  # oldest first
    assert history.tolist() == [[[20.0], [30.0]]]  # u_{t-2}, u_{t-1}, applied (clipped)
    ctrl.reset()
    ctrl.step(y=4.0, setpoint=4.0)
    assert actor.calls[-1][0].tolist() == [[before([4.0, 0.0])] * 2 + [[4.0, 0.0]]]
    assert actor.calls[-1][1].tolist() == [[[0.0], [0.0]]]


@pytest.mark.parametrize("actor_name", sorted(ACTORS))
def test_step_returns_what_the_actor_returns_in_the_envs_rollout(actor_name):
    """The controller's window and history are the env's (its padding is the spec's),
    so stepping it on the rollout's measurements gives the rollout's inputs exactly."""
    spec = ACTORS[actor_name]
    torch.manual_seed(0)
    ctrl = Controller(spec.make_actor(DIMS), spec, DIMS)
    env = make_eval_env(PlantSpec(**PAPER), [3.0], d_y=2, d_a=2, padding=spec.window_padding)
    policy = TensorDictModule(ctrl.actor, in_keys=policy_keys(2), out_keys=["action"])
    with torch.no_grad():
        rollout = env.rollout(40, policy, break_when_any_done=False)
    first = rollout["window"][0, 0].tolist()
    assert first == [BEFORE_START[actor_name]([0.0, 3.0])] * 2 + [[0.0, 3.0]]
    stepped = [ctrl.step(y=y, setpoint=3.0) for y in rollout["y"][0, :, 0].tolist()]
    assert stepped == rollout["action"][0, :, 0].tolist()


def test_the_velocity_actor_started_at_pi_gains_steps_as_that_pi():
    """With its last layer's weights at zero the velocity actor is the velocity-form PI of
    the gains it was started at (warm_start=pi), clip and first proportional kick too."""
    torch.manual_seed(0)
    ctrl = Controller(SPEC.make_actor(DIMS), SPEC, DIMS)
    ctrl.actor.start_from_pi(3.5, 0.55)  # (k_p, k_i)
    with torch.no_grad():
        ctrl.actor.head.weight.zero_()
    pi = PIController(3.5, 0.55, DIMS.u_min, DIMS.u_max)
    measured = [0.0, 0.0, 0.1, 0.6, 1.5, 2.4, 3.1, 3.3, 3.2, 2.9, -4.0, -3.0, 9.0, 9.5, 3.0]
    for y in measured:  # the last ones saturate at both ends and come off again
        assert ctrl.step(y=y, setpoint=3.0) == pytest.approx(
            pi.step(y=y, setpoint=3.0), rel=1e-5, abs=1e-4
        )


def test_save_and_load_give_the_same_controller(tmp_path):
    ctrl = Controller(SPEC.make_actor(DIMS), SPEC, DIMS, {"frames": 5})
    ctrl.save(tmp_path / "c.pt")
    loaded = Controller.load(tmp_path / "c.pt")
    assert loaded.metadata == {"frames": 5} and loaded.dims == DIMS
    for y in (0.0, 0.3, 1.1, 2.0):
        assert loaded.step(y=y, setpoint=2.5) == ctrl.step(y=y, setpoint=2.5)


def test_a_file_that_holds_the_scaling_buffers_in_its_state_still_loads(tmp_path):
    # some procrl 0.1.0 files carry the scaling constants in the state dict
    ctrl = Controller(SPEC.make_actor(DIMS), SPEC, DIMS)
    ctrl.save(tmp_path / "c.pt")
    content = torch.load(tmp_path / "c.pt", weights_only=True)
    for name, value in (("u_mid", 10.0), ("u_half", 20.0), ("y_scale", 5.0)):
        content["state_dict"][f"scaling.{name}"] = torch.tensor(value)
    torch.save(content, tmp_path / "saved.pt")
    loaded = Controller.load(tmp_path / "saved.pt")
    for y in (0.0, 0.7, 1.9):
        assert loaded.step(y=y, setpoint=2.0) == ctrl.step(y=y, setpoint=2.0)


@pytest.mark.parametrize("layers", [1, 2])
def test_a_file_that_names_critic_layers_still_loads(tmp_path, layers):
    # procrl 0.1.0 saved network.critic_layers; it shaped the critic only, not the actor
    ctrl = Controller(SPEC.make_actor(DIMS), SPEC, DIMS)
    ctrl.save(tmp_path / "c.pt")
    content = torch.load(tmp_path / "c.pt", weights_only=True)
    content["network"]["critic_layers"] = layers
    torch.save(content, tmp_path / "saved.pt")
    loaded = Controller.load(tmp_path / "saved.pt")
    assert loaded.spec == SPEC
    for y in (0.0, 0.7, 1.9):
        assert loaded.step(y=y, setpoint=2.0) == ctrl.step(y=y, setpoint=2.0)


def test_a_file_without_the_actor_field_loads_as_the_papers_absolute_actor(tmp_path):
    # files written before network.actor existed hold the paper's actor, u = tanh(...)
    ctrl = Controller(ABSOLUTE.make_actor(DIMS), ABSOLUTE, DIMS)
    ctrl.save(tmp_path / "c.pt")
    content = torch.load(tmp_path / "c.pt", weights_only=True)
    del content["network"]["actor"]
    torch.save(content, tmp_path / "saved.pt")
    loaded = Controller.load(tmp_path / "saved.pt")
    assert loaded.spec == ABSOLUTE and loaded.spec.actor == "absolute"
    assert loaded.spec.window_padding == "same"
    for y in (0.0, 0.7, 1.9):
        assert loaded.step(y=y, setpoint=2.0) == ctrl.step(y=y, setpoint=2.0)


@pytest.mark.parametrize("actor_name", sorted(ACTORS))
def test_a_saved_controller_keeps_its_actor(tmp_path, actor_name):
    spec = ACTORS[actor_name]
    Controller(spec.make_actor(DIMS), spec, DIMS).save(tmp_path / "c.pt")
    assert torch.load(tmp_path / "c.pt", weights_only=True)["network"]["actor"] == actor_name
    assert Controller.load(tmp_path / "c.pt").spec.actor == actor_name


def test_a_run_directory_loads_its_best_controller_file(tmp_path):
    ctrl = Controller(SPEC.make_actor(DIMS), SPEC, DIMS, {"frames": 7})
    ctrl.save(tmp_path / BEST_FILE)
    loaded = Controller.load(tmp_path)
    assert loaded.metadata == {"frames": 7}
    assert loaded.step(y=0.4, setpoint=1.0) == ctrl.step(y=0.4, setpoint=1.0)


def test_missing_truncated_and_foreign_files_give_clear_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="no controller file"):
        Controller.load(tmp_path)
    Controller(SPEC.make_actor(DIMS), SPEC, DIMS).save(tmp_path / "c.pt")
    data = (tmp_path / "c.pt").read_bytes()
    (tmp_path / "truncated.pt").write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="not a readable procrl controller"):
        Controller.load(tmp_path / "truncated.pt")
    torch.save({"weights": torch.zeros(3)}, tmp_path / "foreign.pt")
    with pytest.raises(ValueError, match="not a procrl controller"):
        Controller.load(tmp_path / "foreign.pt")
    (tmp_path / "text.pt").write_text("hello")
    with pytest.raises(ValueError, match="not a readable procrl controller"):
        Controller.load(tmp_path / "text.pt")
    content = torch.load(tmp_path / "c.pt", weights_only=True)
    content["network"]["attention_heads"] = 4  # a field only a newer procrl would write
    torch.save(content, tmp_path / "newer.pt")
    with pytest.raises(
        ValueError, match=r"network fields this one does not know \(attention_heads"
    ):
        Controller.load(tmp_path / "newer.pt")


def test_no_temporary_file_is_left_beside_a_saved_controller(tmp_path):
    Controller(SPEC.make_actor(DIMS), SPEC, DIMS).save(tmp_path / "c.pt")
    assert [p.name for p in tmp_path.iterdir()] == ["c.pt"]


def test_step_refuses_non_finite_measurements():
    ctrl = Controller(SPEC.make_actor(DIMS), SPEC, DIMS)
    with pytest.raises(ValueError, match="finite"):
        ctrl.step(y=float("nan"), setpoint=1.0)


# --- the internal-model structure ------------------------------------------------------

MODEL = make_internal_model(PlantSpec(**PAPER), StructureSpec())


PREDICTED = make_internal_model(PlantSpec(**PAPER), StructureSpec(predict=True))


@pytest.mark.parametrize("model", [MODEL, PREDICTED], ids=["now", "predicted"])
def test_with_the_internal_model_step_returns_the_envs_rollout_on_a_drifted_plant(model):
    """The window holds (ŷ, sp - y + z) as the env's transform builds it (or the
    prediction over the dead time and the error against it): the controller stepped on
    the rollout's measurements gives the rollout's inputs in closed loop (float32 env
    against the float64 model: to 1e-5 of the range)."""
    torch.manual_seed(0)
    ctrl = Controller(ABSOLUTE.make_actor(DIMS), ABSOLUTE, DIMS, model=copy.deepcopy(model))
    drifted = PlantSpec(**PAPER).perturbed(gain=1.25)
    env = make_eval_env(drifted, [3.0], d_y=2, d_a=2, padding="same", model=model)
    policy = TensorDictModule(ctrl.actor, in_keys=policy_keys(2), out_keys=["action"])
    with torch.no_grad():
        rollout = env.rollout(120, policy, break_when_any_done=False)
    assert rollout["trim"][0, -1, 0] != 0  # the trim acted: the test sees it
    stepped = [ctrl.step(y=y, setpoint=3.0) for y in rollout["y"][0, :, 0].tolist()]
    assert stepped == pytest.approx(rollout["action"][0, :, 0].tolist(), abs=4e-4)
    assert ctrl.model.trim == pytest.approx(float(rollout["next", "trim"][0, -1, 0]), abs=1e-6)


@pytest.mark.parametrize("model", [MODEL, PREDICTED], ids=["now", "predicted"])
def test_a_saved_controller_keeps_its_internal_model(tmp_path, model):
    ctrl = Controller(ABSOLUTE.make_actor(DIMS), ABSOLUTE, DIMS, model=copy.deepcopy(model))
    ctrl.save(tmp_path / "c.pt")
    content = torch.load(tmp_path / "c.pt", weights_only=True)
    assert content["version"] == 3 and content["structure"]["trim_band"] == 0.02
    loaded = Controller.load(tmp_path / "c.pt")
    assert loaded.model.as_dict() == model.as_dict()
    for y in (0.0, 0.0, 0.0, 0.4, 1.3, 2.2, 2.9, 3.2):
        assert loaded.step(y=y, setpoint=3.0) == ctrl.step(y=y, setpoint=3.0)
    assert loaded.model.trim == ctrl.model.trim != 0
    loaded.reset()
    assert loaded.model.trim == 0 and not loaded.model.x.any()


def test_a_version_1_file_loads_as_it_was_trained_without_a_model(tmp_path):
    ctrl = Controller(ABSOLUTE.make_actor(DIMS), ABSOLUTE, DIMS)
    ctrl.save(tmp_path / "c.pt")
    content = torch.load(tmp_path / "c.pt", weights_only=True)
    content["version"] = 1
    del content["structure"]
    torch.save(content, tmp_path / "v1.pt")
    loaded = Controller.load(tmp_path / "v1.pt")
    assert loaded.model is None
    for y in (0.0, 0.7, 1.9):
        assert loaded.step(y=y, setpoint=2.0) == ctrl.step(y=y, setpoint=2.0)
    content["version"] = 4
    torch.save(content, tmp_path / "v4.pt")
    with pytest.raises(ValueError, match="format version 4; this procrl reads versions 1, 2, 3"):
        Controller.load(tmp_path / "v4.pt")
