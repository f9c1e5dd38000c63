# @package _global_
# VDN: shared per-agent Q-network, Q_tot = sum of the agents' Qs (TorchRL VDNMixer), DQN on the team reward.
defaults:
  - override /observation: distance
  - override /model: cnn
model:
  branching: false  # the joint head's per-agent advantages; these algos act per agent already
algo:
  name: vdn
