device: auto
loop_break: false
loop_escape: value
cbs_time_limit: 2.0
reference_fallback: LaCAM
gif: true
env:
  kind: random
  num_agents: 8
  height: 24
  width: 24
  density: 0.3
  min_size: 8
  min_density: 0.0
  map: null
  scens: []
  agents: first
  rows: []
  starts: []
  goals: []
  max_steps: 128
  num_envs: 64
  eval_seed: 1000003
  action_mask: false
  curriculum_frames: 0
  curriculum_density: 0.0
  collisions: classic
  set: null
  path: null
  fov_radius: 5
algo:
  name: iql
  mixing_embed_dim: 8
observation:
  name: fov
heuristic:
  name: bfs
  weight: 1.0
model:
  name: comm
  hidden:
  - 192
  input: onehot
  init_std: null
  channels: []
  radius: 2
  dueling: true
  agent_id: false
  branching: false
  distance_prior: 0.0
  comm_rounds: 2
  comm_radius: null
  max_neighbours: 8
  heads: 4
  conv_channels: 64
  ensemble: 1
exploration:
  name: linear
  eps_init: 1.0
  eps_end: 0.05
  annealing_frames: 100000
  every_episodes: 100
target_update:
  name: hard
  interval: 100
  tau: 0.005
replay:
  name: uniform
  memory_capacity: 100000
  batch_size: 256
  alpha: 0.6
  beta: 0.4
  save: false
logger:
  name: csv
  project: mapf_torchrl
  mode: offline
collector:
  name: single
  num_workers: 2
pretrain:
  name: bc
  steps: 100000
  batch_size: 256
  schedule: cosine
  time_limit_s: 1380.0
  log_interval: 100
  precision: bf16
demos:
  path:
  - /work/runs/demos/small4
  - /work/runs/demos/small3
  - /work/runs/demos/small4d
  - /work/runs/demos/small3d
  - /work/runs/demos/sh8self
  - /work/runs/demos/sh8self2
  - /work/runs/demos/sh48self
  - /work/runs/demos/shmaze32self
  - /work/runs/demos/r2c4
  - /work/runs/demos/r2c3
  - /work/runs/demos/r2s8
  - /work/runs/demos/r2s48
  - /work/runs/demos/r2sm32
  - /work/runs/demos/r3c4
  - /work/runs/demos/r3c3
  - /work/runs/demos/r3s8
  - /work/runs/demos/r3s48
  - /work/runs/demos/r3sm32
  - /work/runs/demos/r3p3
  - /work/runs/demos/r3p4
  - /work/runs/demos/r5s48
  - /work/runs/demos/r5s64
  - /work/runs/demos/r5sm32
  holdout: 0.05
  storage: memmap
  ratio: 0.0
  ratio_final: null
  decay_frames: 0
  margin: 0.8
  margin_weight: 1.0
  l2: 1.0e-05
compile:
  enabled: false
  mode: null
  cudagraphs: false
seed: 0
threads: 2
total_frames: 1024
frames_per_batch: 1024
init_random_frames: 0
updates_per_batch: 0
lr: 0.0003
gamma: 0.95
n_steps: 1
reward_scale: 0.1
double_dqn: true
loss_function: smooth_l1
max_grad_norm: 10.0
eval_interval: 65536
eval_episodes: 128
stop_on_success: true
stop_soc_ratio: 1.03
stop_success_rate: 0.99
time_limit_s: 1800.0
checkpoint_interval: 51200
progress: false
resume: null
init: benchmarks/results/pogema/runs/iql-bc55min-bf16-agg23-w192-mixed
