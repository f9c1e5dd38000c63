# Seed map, 4 agents (625 joint actions). Its training recipe: experiment=seed_4.
kind: seed
num_agents: 4
