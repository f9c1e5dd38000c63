# Stacked planes (1 + 2n, H, W): blocks, each agent's position, each agent's BFS distance field to its
# goal (0.25 per step, capped at 4.0; blocks read 4.0).
name: distance
