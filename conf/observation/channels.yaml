# Stacked planes (1 + 2n, H, W): blocks, each agent's position, each agent's goal.
name: channels
