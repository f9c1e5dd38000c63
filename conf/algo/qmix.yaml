# @package _global_
# QMIX: shared per-agent Q-network mixed by TorchRL's QMixer (monotonic hypernetworks on the env's
# compact global "state": positions, goals, distances to go), QMixerLoss on the team reward.
# With the throughput defaults QMIX did not solve seed_2 in 2M frames (seed 0, 2026-12-15); it keeps
# the 4 replayed transitions per frame that its results in the README were measured with.
defaults:
  - /replay_ratio_4
  - override /observation: distance
  - override /model: cnn
model:
  branching: false  # the joint head's per-agent advantages; these algos act per agent already
algo:
  name: qmix
  mixing_embed_dim: 8  # with 32 (and this state) seed_2 was not solved for seeds 0 and 1; with 8 both were
