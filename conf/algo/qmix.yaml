# @package _global_
# QMIX: shared per-agent Q-network mixed by TorchRL's QMixer (monotonic hypernetworks on the joint planes
# "observation" as the global state), QMixerLoss on the team reward.
defaults:
  - override /observation: distance
  - override /model: cnn
model:
  branching: false  # the joint head's per-agent advantages; these algos act per agent already
algo:
  name: qmix
  mixing_embed_dim: 32
