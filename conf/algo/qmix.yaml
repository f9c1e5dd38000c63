# @package _global_
# QMIX: shared per-agent Q-network mixed by TorchRL's QMixer (monotonic hypernetworks on the env's
# compact global "state": positions, goals, distances to go), QMixerLoss on the team reward.
defaults:
  - override /observation: distance
  - override /model: cnn
model:
  branching: false  # the joint head's per-agent advantages; these algos act per agent already
algo:
  name: qmix
  mixing_embed_dim: 8  # 32 learnt nothing on seed_2 (seed 1): wider mixing layers start with gains of ~5 on the Qs
