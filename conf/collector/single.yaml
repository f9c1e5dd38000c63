# torchrl Collector in this process.
name: single
