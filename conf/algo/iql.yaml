# @package _global_
# Independent Q-learning: one shared-parameter per-agent Q-network, each agent's DQN on its own reward.
# Per-agent algos read agent-centric planes: the option brings observation=distance and the per-agent cnn.
defaults:
  - override /observation: distance
  - override /model: cnn
model:
  branching: false  # the joint head's per-agent advantages; these algos act per agent already
algo:
  name: iql
