# A POGEMA benchmark set (mapf_torchrl/data/pogema/SOURCE.md): env.set=puzzles|random|mazes|warehouse|movingai,
# env.num_agents one of the set's agent counts. POGEMA's collision rule and the set's own step limit
# (128, movingai 256; env.max_steps is not read). Maps of different sizes are padded with blocks.
# Evaluation plays the instances in order, each once per pass (eval_episodes = the count plays them all).
kind: pogema
set: puzzles
num_agents: 2
collisions: pogema
