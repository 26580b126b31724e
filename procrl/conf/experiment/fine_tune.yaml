# @package _global_
# Fine-tune a deployed controller on a re-identified model: python -m procrl.identify
# data=<serve samples.csv> prints the command (plant=<its plant file> init=<run>
# experiment=fine_tune). The networks start trained (init=), so the budget is a fraction
# of a run from scratch, the actor acts from the first frame (no random frames) and the
# exploration starts small; the shipped controller is the best on the new plant's
# validation. Its seconds and figures against a run from scratch: docs/experiments.md,
# *Keeping the model true*.
train:
  total_frames: 6000
  eval_every_frames: 500
  checkpoint_every_frames: 6000
algo:
  init_random_frames: 0
exploration:
  sigma_init: 0.02
  sigma_end: 0.005
