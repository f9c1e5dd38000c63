# TensorDictReplayBuffer over LazyTensorStorage with uniform sampling.
name: uniform
memory_capacity: 100000
batch_size: 512
