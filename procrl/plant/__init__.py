"""The process and how it is judged: the linear plant as a TorchRL ``EnvBase``
(:mod:`.lti`), its drift family, set-point schedules, the transforms that build the
windowed RL state and the internal-model structure, the evaluation protocols and
their metrics.

Below it: :mod:`procrl_runtime` (the numpy laws shared with deployment) and
:mod:`procrl.config`. Nothing here imports the RL agent, the baselines, the reports
or deployment.
"""
