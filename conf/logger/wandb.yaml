# torchrl WandbLogger in offline mode (pip install wandb; sync later with wandb sync).
name: wandb
project: mapf_torchrl
mode: offline
