# @package _global_
# The seed's centralized design on the POGEMA puzzles (issue 15): one dqn over the 5^n joint actions
# (n = 2, 3, 4: 25, 125, 625 actions), trained on random 5x5..8x8 maps (env=random_small, never a puzzle map),
# then played on the puzzles by `benchmark suite=puzzles policy=<run> agents=[n]`. With demonstrations:
#   python -m mapf_torchrl.demos experiment=random_small env.num_agents=3 instances=3000 out=demos/small3
#   python -m mapf_torchrl.train experiment=random_small env.num_agents=3 pretrain=bc demos.path=demos/small3 \
#     pretrain.steps=3000 updates_per_batch=0 total_frames=1024     # BC only
defaults:
  - override /env: random_small
  - override /observation: distance
  - override /model: cnn
env:
  num_envs: 64
frames_per_batch: 1024
updates_per_batch: 8
replay:
  batch_size: 256
total_frames: 3000000
time_limit_s: 1800
eval_interval: 65536
eval_episodes: 256
stop_success_rate: 0.99
stop_soc_ratio: 1.03
