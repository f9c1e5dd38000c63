# Random 10x10 walled grids, a new instance per episode and batch element.
kind: random
height: 10
width: 10
num_agents: 2
density: 0.15
