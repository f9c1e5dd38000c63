# python -m mapf_torchrl.evaluate run_dir=<training run dir> [episodes=N] [env=<option>] [density=D] [seed=S]
#   [loop_break=true [loop_escape=value|distance|handover]]
# The observation and model groups are here only so that env options that carry a training
# recipe (`override /model: cnn`, see conf/env/random_10x10.yaml) compose; evaluate ignores them.
defaults:
  - evaluate_schema
  - _self_
  - optional observation: null
  - optional model: null
  - optional env: null

hydra:
  run:
    dir: ${run_dir}/evaluate/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
