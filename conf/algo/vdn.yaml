# @package _global_
# VDN: shared per-agent Q-network, Q_tot = sum of the agents' Qs (TorchRL VDNMixer), DQN on the team reward.
defaults:
  - override /observation: distance
  - override /model: cnn
algo:
  name: vdn
