# mapf_torchrl training config. Every group below is typed by the dataclass schemas in
# mapf_torchrl/config.py, which also hold every top-level value's default (TrainConfig): unknown
# keys and wrong types are errors. A per-agent algo sets its observation and model (and turns off
# the cnn's joint-head model.branching); an experiment (conf/experiment/) is a whole training recipe,
# env option included, so it comes last. The command line overrides both.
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
  - pretrain: none
  - env: seed_2
  - algo: dqn
  - experiment: null

hydra:
  job:
    chdir: false
