# The actor alone, as the paper has it: it sees (y, sp - y) and its output is applied.
_target_: procrl.plant.structure.StructureSpec
kind: none
