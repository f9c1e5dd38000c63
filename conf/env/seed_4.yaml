# Seed map, 4 agents (625 joint actions).
kind: seed
num_agents: 4
