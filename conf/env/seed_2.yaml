# Seed map (10x10, wall with two doors), 2 agents: the seed paper's solved case.
kind: seed
num_agents: 2
