# Prioritized experience replay (PrioritizedSampler, TD-error priorities).
name: prioritized
memory_capacity: 100000
batch_size: 512
alpha: 0.6
beta: 0.4
