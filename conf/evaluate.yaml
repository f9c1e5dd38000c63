# python -m mapf_torchrl.evaluate run_dir=<training run dir>|policy=pretrained [episodes=N] [env=<option>] [density=D] [seed=S]
#   [loop_break=true [loop_escape=value|distance|handover]]
# Every key is typed and documented by EvaluateConfig in mapf_torchrl/evaluate.py.
defaults:
  - evaluate_schema
  - _self_
  - optional env: null

hydra:
  run:
    dir: ${mapf_evaluate_root:}/${now:%Y-%m-%d_%H-%M-%S-%f}  # <run_dir>/evaluate, or outputs/evaluate/pretrained; µs: never shared
  job:
    chdir: false
