# python -m mapf_torchrl.evaluate run_dir=<training run dir> [episodes=N] [env=<option>] [seed=S]
defaults:
  - evaluate_schema
  - optional env: null
  - _self_

hydra:
  run:
    dir: ${run_dir}/evaluate/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
