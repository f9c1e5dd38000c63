# @package _global_
# The recipe of the MovingAI results (README): as experiment=random_10x10, on env=movingai.
defaults:
  - /replay_ratio_4
  - override /env: movingai
  - override /observation: distance
  - override /model: cnn
total_frames: 3000000
time_limit_s: 1800
eval_interval: 65536
eval_episodes: 256
stop_success_rate: 0.99
stop_soc_ratio: 1.03
