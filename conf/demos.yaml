# python -m mapf_torchrl.demos env=<option> planner=cbs|lacam|lacam_star|auto|… instances=N out=<dir> [workers=K] [seed=S]
# The training config's groups (as conf/config.yaml), so experiment=..., observation=..., heuristic=... compose
# the same env, observation and reward as the run that reads the demonstrations. DemosConfig in
# mapf_torchrl/demos.py types and documents the demos' own keys.
defaults:
  - demos_schema
  - _self_
  - observation: seed
  - heuristic: bfs
  - model: mlp
  - exploration: linear
  - target_update: hard
  - replay: uniform
  - logger: csv
  - collector: single
  - pretrain: none
  - env: seed_2
  - algo: dqn
  - experiment: null

hydra:
  run:
    dir: ${out}
  output_subdir: null
  job:
    chdir: false
