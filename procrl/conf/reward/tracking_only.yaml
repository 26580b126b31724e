# Q = 0: the reward is the tracking error alone.
alpha: []
