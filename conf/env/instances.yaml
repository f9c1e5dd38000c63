# Your own instances: env.path=<file>, a JSON list of {"map_name", "seed", "grid": rows of 0/1,
# "starts": [[row, col], ...], "goals": [...]} (gzip allowed; mapf_torchrl/envs/pogema.py), and
# env.num_agents, the agent count to keep. By default the shipped example.json (mapf_torchrl/data/instances).
# POGEMA's collision rule and step limit by default; env.collisions=classic and env.max_steps=... change them.
# Maps of different sizes are padded with blocks; evaluation plays the instances in order, each once per pass.
kind: instances
path: example.json
num_agents: 2
collisions: pogema
max_steps: 128
