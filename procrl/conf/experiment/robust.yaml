# @package _global_
defaults:
  - override /recipe: full  # the recipe its results were measured with
  - override /structure: internal_model_full  # the structure's keys beyond the default's
# Trained for the model's error: the default (the paper's actor inside the internal-model
# structure) trained over a family of plants around the nominal one, with what helps a
# controller that never sees which plant it is on:
# - the family: static gain ×0.75…1.25, time constants ×0.7…1.3, dead time ±1 sample,
#   drawn per plant copy at every reset, with random unmeasured steps on the output and
#   the input (plant.randomize, env.random_*_step);
# - an asymmetric critic: the critic also reads each copy's drawn plant and loads, which
#   the actor (and the exported controller) never sees (network.critic_sees_plant);
# - the plant-model mismatch y - ŷ as its own channel of the actor's window
#   (structure.mismatch_channel).
# Its figures on the drift grid, each lever's, and its cost on the nominal plant:
# docs/experiments.md, *Trained for the model's error*.
plant:
  randomize:
    gain: [0.75, 1.25]
    time_constant: [0.7, 1.3]
    delay: [-1, 1]
env:
  random_output_step: 0.5
  random_input_step: 1.4
network:
  critic_sees_plant: true
structure:
  mismatch_channel: true
