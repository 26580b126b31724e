"""The reference controllers a learned one is judged against: the tuned PI
(:mod:`.pi`) and the model-based optimum (:mod:`.optimum`), with the rollout that
scores them (:mod:`.reference`). Built on :mod:`procrl.plant`; the RL agent uses the
tuned PI for its warm start, so it sits above this layer.
"""
