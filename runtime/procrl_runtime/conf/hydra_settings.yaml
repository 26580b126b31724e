# @package _global_
# hydra's settings shared by procrl's commands (each names this file first in its
# defaults): procrl's job logging (warnings and errors on the console; procrl's own
# loggers stay on), none of hydra's own log lines, and no output folder of hydra's: a
# command that writes files says where in its own `hydra.run.dir` (evaluate, serve).
# procrl.train keeps hydra's log lines (a sweep's jobs) and sets its own folders.
defaults:
  - override /hydra/job_logging: procrl
  - override /hydra/hydra_logging: disabled

hydra:
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false
