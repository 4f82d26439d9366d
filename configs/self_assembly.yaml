# T-shape self-assembly, the paper's setting (SPEC §3). Values marked [ours] in the spec are ours.
task: self_assembly
n_agents: 12
seed: 0
env:
  world_size: [800, 800]
  box_size: [60, 150]
  mass: 1.0
  target_size: [60, 210]
  target_pose: [560, 400, 0]       # [ours]
  box_start: [200, 400, 0]         # [ours]
  impulse: 1.0
  step_time: 1.0
  substeps: 10                     # [ours]
  sensor_range: 200
  velocity_scale: 100              # [ours]
  distance_scale: 0.02
  rotation_offset: 0.98
  rotation_scale: 0.1
  w_f: 1.0
  collision_reward: -10
  goal_reward: 100
  max_steps: 500                   # [ours]
  backend: torch                   # or pymunk, the reference physics
train:                             # SPEC §1
  runs: 100
  episodes: 16000
  hidden: [64, 128]
  buffer_size: 1000
  batch_size: 32
  gamma: 0.99
  lr: 0.001
  eps_init: 1.0
  eps_end: 0.01
  eps_steps: 250000
  target_update: 200
  loss: l2
  double_dqn: false
  device: cpu
