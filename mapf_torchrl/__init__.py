"""mapf_torchrl: multi-agent path finding with centralized deep Q-learning on TorchRL."""

__version__ = "0.1.0"
