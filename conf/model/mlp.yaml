# Wider MLP on one-hot planes of the seed encoding (block, goal, one per agent).
name: mlp
hidden: [256, 256]
input: onehot
init_std: null
dueling: true
