# Stacked planes (1 + 2n, H, W): blocks, each agent's position, each agent's BFS distance to its goal / (H + W).
name: distance
