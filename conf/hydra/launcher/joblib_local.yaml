# Parallel local sweeps: python -m mapf_torchrl.train --multirun hydra/launcher=joblib_local ...
defaults:
  - joblib

n_jobs: 2
backend: loky
prefer: processes
