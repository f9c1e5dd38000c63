# @package _global_
# The recipe of the random 10x10 results (README): a goal-identifying observation, a CNN, a longer run,
# and the batch and update settings of replay_ratio_4. `experiment=random_10x10 algo=iql` trains it per agent.
defaults:
  - /replay_ratio_4
  - override /env: random_10x10
  - override /observation: distance
  - override /model: cnn
total_frames: 3000000
time_limit_s: 1800
eval_interval: 65536
eval_episodes: 256
stop_success_rate: 0.99
stop_soc_ratio: 1.03
