"""The Controller: its window and history as training built them, and bad files."""

from __future__ import annotations

import pytest
import torch

from procrl import Controller
from procrl.files import BEST_FILE
from procrl.networks import Dims, NetworkSpec

DIMS = Dims(window=3, n_features=2, d_a=2, n_u=1, u_min=-10.0, u_max=30.0, y_scale=5.0)
SPEC = NetworkSpec(hidden_size=8)


class Recorder(torch.nn.Module):
    """An 'actor' that records what it is given and returns a known input."""

    def __init__(self) -> None:
        super().__init__()
        self.calls: list[list[torch.Tensor]] = []

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        self.calls.append([x.clone() for x in inputs])
        return torch.full((1, 1), 10.0 * len(self.calls))  # 10, 20, 30 (then clipped), …


def test_step_builds_the_window_and_the_input_history_as_the_env_does():
    actor = Recorder()
    ctrl = Controller(actor, SPEC, DIMS)
    u = [ctrl.step(y=y, setpoint=2.0) for y in (0.0, 0.5, 1.0, 1.5)]
    assert u == [10.0, 20.0, 30.0, 30.0]  # the fourth (40) is clipped to u_max
    window, history = actor.calls[0]
    assert window.tolist() == [[[0.0, 2.0]] * 3]  # first sample repeated
    assert history.tolist() == [[[0.0], [0.0]]]  # u_{<0} = 0
    window, history = actor.calls[3]
    assert window.tolist() == [[[0.5, 1.5], [1.0, 1.0], [1.5, 0.5]]]  # oldest first
    assert history.tolist() == [[[20.0], [30.0]]]  # u_{t-2}, u_{t-1}, applied (clipped)
    ctrl.reset()
    ctrl.step(y=4.0, setpoint=4.0)
    assert actor.calls[-1][0].tolist() == [[[4.0, 0.0]] * 3]
    assert actor.calls[-1][1].tolist() == [[[0.0], [0.0]]]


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
