# TorchRL EGreedyModule, eps (random-action probability) annealed linearly over frames.
name: linear
eps_init: 1.0
eps_end: 0.05
annealing_frames: 800000
