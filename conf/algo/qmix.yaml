# @package _global_
# QMIX: shared per-agent Q-network mixed by TorchRL's QMixer (monotonic hypernetworks on the joint planes
# "observation" as the global state), QMixerLoss on the team reward.
defaults:
  - override /observation: distance
  - override /model: cnn
algo:
  name: qmix
  mixing_embed_dim: 32
