# The actor alone, as the paper has it: it sees (y, sp - y) and its output is applied.
defaults:
  - none_schema  # the typed keys (procrl.schemas)
  - _self_

_target_: procrl.plant.structure.StructureSpec
kind: none  # no model around the actor; internal_model: structure=internal_model
