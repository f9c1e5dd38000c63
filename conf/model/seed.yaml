# Seed §3.1: H*W -> 20 -> 40 -> 5^n, ReLU, weights N(0, 0.1), scaled raw encoding.
name: seed
hidden: [20, 40]
input: scale
init_std: 0.1
dueling: false
