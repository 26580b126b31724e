"""The learning controller: LSTM networks, TorchRL actor/critic modules and losses,
the collector and replay buffer, the builders that wire a run from its config
(:mod:`.pipeline`), the training loop (:mod:`.train`), checkpoints and the trained
:class:`~procrl.rl.controller.Controller`.
"""
