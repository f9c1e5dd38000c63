# torchrl MultiSyncCollector with num_workers processes, each with its own batched env.
name: multisync
num_workers: 2
