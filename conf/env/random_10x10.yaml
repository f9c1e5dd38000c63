# Random 10x10 walled grids, a new instance per episode and batch element, drawn from the
# training part of the stream (evaluation draws from the held-out part). Its training recipe:
# experiment=random_10x10.
kind: random
height: 10
width: 10
num_agents: 2
density: 0.15
