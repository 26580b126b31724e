"""The default training config holds the keys a user reads and sets; the structure's
other settings come with its full option, which the experiments and the identified
plants' files use, at the values measured."""

from __future__ import annotations

import dataclasses

import pytest
from omegaconf import OmegaConf

from conftest import PAPER, compose_config
from procrl.cli import plant_file_arguments
from procrl.config import build
from procrl.identification.plant_file import structure_yaml, write_plant
from procrl.plant.structure import StructureSpec

MOST_KEYS = 61  # of python -m procrl.train --cfg job
BUILDER_KEYS = ("_target_", "_partial_")  # what hydra builds, not settings
# experiment=cstr's: the reactor's nonlinear model and its T, trained inside the band
# 0.02 and shipped inside 0.1
REACTOR = StructureSpec(model="nonlinear", model_aux=True, trim_band=0.1, training_trim_band=0.02)


def leaves(node: object, prefix: str = "") -> list[str]:
    """The dotted keys of a config's values (a list is one value), the builders' own
    keys left out."""
    if not isinstance(node, dict):
        return [prefix]
    return [
        key
        for name, child in node.items()
        if name not in BUILDER_KEYS
        for key in leaves(child, f"{prefix}{name}" if not prefix else f"{prefix}.{name}")
    ]


def test_the_default_config_has_at_most_61_keys(tmp_path):
    keys = leaves(OmegaConf.to_container(compose_config(tmp_path), resolve=False))
    assert len(keys) <= MOST_KEYS, f"{len(keys)} keys, at most {MOST_KEYS}: {', '.join(keys)}"
    assert "seed" in keys and "structure.trim_band" in keys and "network.hidden_size" in keys


def test_the_full_structure_option_is_the_default_with_every_field_of_the_spec(tmp_path):
    """structure=internal_model_full: the default's keys and values, and every other field
    of StructureSpec at its default, so the same structure is built."""
    default = compose_config(tmp_path).structure
    full = compose_config(tmp_path, "structure=internal_model_full").structure
    names = {f.name for f in dataclasses.fields(StructureSpec)}
    assert set(full) - {"_target_"} == names and set(default) - {"_target_"} < names
    assert {k: full[k] for k in default} == OmegaConf.to_container(default)
    assert build(full) == build(default) == StructureSpec()
    changed = compose_config(tmp_path, "structure=internal_model_full", "structure.trim_band=0.1")
    assert build(changed.structure) == StructureSpec(trim_band=0.1)


@pytest.mark.parametrize(
    ("experiment", "spec"),
    [
        ("cstr", REACTOR),
        ("robust", StructureSpec(mismatch_channel=True)),  # the mismatch channel
    ],
)
def test_an_experiment_builds_the_structure_its_results_were_measured_with(
    tmp_path, experiment, spec
):
    cfg = compose_config(tmp_path, f"experiment={experiment}")
    assert OmegaConf.get_type(cfg.structure).__name__ == "InternalModelFullConfig"
    assert build(cfg.structure) == spec
    # its structure keys take overrides as any key (the training twins, the resting trim)
    rested = compose_config(tmp_path, f"experiment={experiment}", "structure.trim_rest_gain=0.05")
    assert build(rested.structure) == dataclasses.replace(spec, trim_rest_gain=0.05)


def test_an_identified_plant_trains_unfiltered_and_ships_with_its_filter(tmp_path):
    """The structure files procrl.identify writes beside its plant: its band and filter,
    and the training env's filter 0, at every key of the structure, with either option,
    and under experiment=robust's mismatch channel."""
    out = tmp_path / "out"
    plant = {"_target_": "procrl.plant.spec.PlantSpec", **PAPER}
    text = "defaults:\n  - identified_schema\n  - _self_\n" + OmegaConf.to_yaml(plant)
    write_plant(out, text, "# @package setpoint\n", structure_yaml(0.0, 5.0, 1.0, None))
    args = plant_file_arguments([f"plant={out / 'plant' / 'identified.yaml'}"])
    spec = StructureSpec(trim_band=0.02, mismatch_filter=1.0, training_mismatch_filter=0.0)
    for structure in ("internal_model", "internal_model_full"):
        cfg = compose_config(tmp_path, *args, f"structure={structure}")
        assert build(cfg.structure) == spec, structure
    assert spec.for_training().mismatch_filter == 0.0
    channel = compose_config(tmp_path, *args, "structure.mismatch_channel=true")
    assert build(channel.structure) == dataclasses.replace(spec, mismatch_channel=True)
    robust = compose_config(tmp_path, *args, "experiment=robust")
    assert build(robust.structure) == dataclasses.replace(spec, mismatch_channel=True)
