# Random walled maps of mixed sizes and densities: each map's sides drawn from 8..24 and its obstacle
# density from 0..0.3, padded with blocks to 24x24; 8 agents, 128 steps. Held-out instances as random_10x10's.
# Its training recipe: experiment=random_mixed (one per-agent network for any map and any n).
kind: random
height: 24
width: 24
min_size: 8
density: 0.3
min_density: 0.0
num_agents: 8
max_steps: 128
