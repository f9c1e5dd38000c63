# For stacked planes (observation=channels or distance): optional 3x3 convolutions, read out in a
# (2r+1)x(2r+1) window around each agent (the CNN evaluated at the agents' cells), then a dueling MLP.
# branching (algo=dqn): add per-agent advantages from each agent's own window, one shared network
# (3 agents learn with it, 2 learn faster: see the README); the per-agent algos turn it off.
name: cnn
channels: []
radius: 2
hidden: [256, 256]
dueling: true
branching: true
