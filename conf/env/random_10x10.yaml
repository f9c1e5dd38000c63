# @package _global_
# Random 10x10 walled grids, a new instance per episode and batch element, drawn from the
# training part of the stream (evaluation draws from the held-out part).
# The option carries its recipe: a goal-identifying observation, a CNN, and a longer run.
# Its results (README) were measured with the batch and update settings of replay_ratio_4.
defaults:
  - /replay_ratio_4
  - override /observation: distance
  - override /model: cnn
env:
  kind: random
  height: 10
  width: 10
  num_agents: 2
  density: 0.15
total_frames: 3000000
time_limit_s: 1800
eval_interval: 65536
eval_episodes: 256
stop_success_rate: 0.99
stop_soc_ratio: 1.03
