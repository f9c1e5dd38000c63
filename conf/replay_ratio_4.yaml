# @package _global_
# The settings before the 2026-12-15 throughput tuning, for the options measured with them
# (env=seed_4, random_10x10, movingai; algo=qmix): 1,024 frames per batch from 64 envs, 16
# updates of 256 (4 replayed transitions per frame), the target copied every 100 updates
# (seed §3.4), epsilon annealed over 100k frames.
env:
  num_envs: 64
frames_per_batch: 1024
updates_per_batch: 16
replay:
  batch_size: 256
target_update:
  interval: 100
exploration:
  annealing_frames: 100000
