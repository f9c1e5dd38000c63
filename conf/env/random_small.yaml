# Random walled maps of mixed sizes and densities for the joint dqn: each map's sides drawn from 5..8 and
# its obstacle density from 0..0.3, in the top-left corner of an 8x8 grid (the rest blocks); 2 agents, 64 steps.
# The frame a joint network plays the POGEMA puzzles in (5x5 maps; the benchmark walls each one in).
# Its training recipe: experiment=random_small (the seed's centralized design, on demonstrations).
kind: random
height: 8
width: 8
min_size: 5
density: 0.3
min_density: 0.0
num_agents: 2
max_steps: 64
