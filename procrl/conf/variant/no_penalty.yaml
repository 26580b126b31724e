# @package _global_
# Claim (a): trained without the input-increment penalty (Q = 0); scored, like every
# arm, with the test protocol's fixed alpha = (0.01, 0.005).
defaults:
  - override /reward: tracking_only
state:
  d_y: 2
  d_a: 2
