# Behaviour cloning before RL: pretrain.steps optimizer steps of cross-entropy between the Q-values (as logits)
# and the expert actions of demos.path (python -m mapf_torchrl.demos), a warm start for any algo. The run's
# first evaluation (frames 0) is the cloned policy; updates_per_batch=0 keeps it as it is.
name: bc
steps: 2000
batch_size: 256
schedule: constant  # or cosine: lr decays to 0 over the steps
time_limit_s: null  # seconds: stop early; cosine then decays over the steps or the seconds, whichever ends first
log_interval: 100
precision: fp32  # or bf16: the forward pass autocast to bfloat16 (weights, optimizer and loss stay float32)
