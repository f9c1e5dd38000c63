# Per agent: a small CNN on its fov view plus its scalars, then comm_rounds of attention over the
# max_neighbours nearest agents within comm_radius (Chebyshev; null: env.fov_radius), masked by distance,
# then a Q-head over the 5 actions (mapf_torchrl/comm.py). comm_rounds=0 is the no-communication ablation.
# Needs observation=fov and a per-agent algo (iql, vdn, qmix).
name: comm
hidden: [64]
comm_rounds: 2
comm_radius: null
max_neighbours: 8
heads: 4
conv_channels: 32
