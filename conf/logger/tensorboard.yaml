# torchrl TensorboardLogger (pip install tensorboard).
name: tensorboard
