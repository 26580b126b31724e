# The default recipe: the paper's LSTM (or GRU) actor and critic at 64 units each, DDPG's
# actor learning rate 1e-3, 30 000 frames (150 episodes; the exploration noise anneals
# over them). network=lstm/gru, algo=ddpg and train read these; another network or
# algorithm keeps its own width and rate. What it costs and ships, beside recipe=full:
# docs/performance.md, *Time to quality*; each lever measured on its way:
# docs/experiments.md, *Time to a good controller*.
hidden_size: 64
lr_actor: 1.0e-3
total_frames: 30000
