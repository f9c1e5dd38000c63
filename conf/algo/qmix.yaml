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
  mixing_embed_dim: 8  # with 32 (and this state) seed_2 was not solved for seeds 0 and 1; with 8 both were
