# python -m mapf_torchrl.benchmark suite=<puzzles|random|mazes|warehouse|movingai|file.json> \
#   policy=<training run dir|pretrained|rule|cbs|lacam|lacam_star> [agents=[2,3,4]] [loop_break=true] [workers=N]
# Every key is typed and documented by BenchmarkConfig in mapf_torchrl/benchmark.py.
defaults:
  - benchmark_schema
  - _self_

hydra:
  run:
    dir: outputs/benchmark/${now:%Y-%m-%d_%H-%M-%S-%f}  # with microseconds: two runs never share a directory
  job:
    chdir: false
