# @package _global_
# Seed map, 4 agents. The 625-action joint head needs more updates per frame than the throughput
# defaults give (no greedy success in 14 minutes with them, README): the settings it was solved with.
defaults:
  - /replay_ratio_4
  - override /env: seed_4
