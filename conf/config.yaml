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
total_frames: 300000
frames_per_batch: 1024
updates_per_batch: 16
lr: 0.001
gamma: 0.95
reward_scale: 0.1
stop_on_success: true
stop_soc_ratio: 1.05
resume: null

hydra:
  job:
    chdir: false
