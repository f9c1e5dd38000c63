# Random mazes in the style of POGEMA's `mazes` set: PRIMAL2's generator, batched (envs/grid.py,
# sample_maze_instances). Walls run along the even rows and columns of odd-sided walled maps whose interiors are
# 17x17, 19x19 or 21x21 as POGEMA's are, at seed densities 0..1, padded with blocks to 24x24; 8 agents, 128 steps.
# Our own generator with our own seeds: never POGEMA's evaluation maps. Training and evaluation draw disjoint parts.
kind: maze
height: 24
width: 24
min_size: 19
density: 1.0
min_density: 0.0
num_agents: 8
max_steps: 128
