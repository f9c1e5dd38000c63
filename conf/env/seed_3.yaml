# Seed map, 3 agents: the case the seed paper could not solve.
kind: seed
num_agents: 3
