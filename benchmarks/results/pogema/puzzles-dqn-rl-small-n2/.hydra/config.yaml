suite: puzzles
policy: benchmarks/results/pogema/runs/dqn-rl-small-n2
agents:
- 2
loop_break: false
shield: null
loop_escape: value
reference: auto
cbs_max_agents: 8
exhaustive_max_configurations: 100000
planner_time_limit: 10.0
workers: 2
cache_dir: null
batch: 256
max_steps: 128
collisions: pogema
device: cpu
progress: false
