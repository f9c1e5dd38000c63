# mapf_torchrl training config. Every group below is typed by the dataclass
# schemas in mapf_torchrl/config.py: unknown keys and wrong types are errors.
# _self_ comes before the groups, and env after the others, so that an env option may
# carry its own recipe: other groups' choices (`override /model: cnn`) and top-level
# values (see conf/env/random_10x10.yaml). The command line still overrides both. algo comes last:
# a per-agent algo sets observation and model (and turns off the cnn's joint-head model.branching), over env's recipe.
defaults:
  - schema
  - _self_
  - observation: seed
  - heuristic: bfs
  - model: mlp
  - exploration: linear
  - target_update: hard
  - replay: uniform
  - logger: csv
  - collector: single
  - env: seed_2
  - algo: dqn

seed: 0
device: auto
# Throughput settings (README, "Throughput against learning speed"): 256 envs x 16 steps per batch,
# 8 updates of 512 per batch (one replayed transition per frame), the target copied every 20
# updates (target_update/hard) and epsilon annealed over 800k frames (exploration/linear).
total_frames: 2000000
frames_per_batch: 4096
updates_per_batch: 8
lr: 0.001
gamma: 0.95
reward_scale: 0.1
stop_on_success: true
stop_soc_ratio: 1.05
resume: null

hydra:
  job:
    chdir: false
