# Parallel local sweeps: python -m mapf_torchrl.train --multirun hydra/launcher=joblib_local threads=1 ...
# (threads=1: two jobs at a time, one torch thread each, on a 2-core machine)
defaults:
  - joblib

n_jobs: 2
backend: loky
prefer: processes
