# Box-pushing, the paper's setting (SPEC §2). Values marked [ours] in the spec are ours.
task: box_pushing
n_agents: 5
seed: 0
env:
  world_size: [600, 480]
  box_size: [225, 90]
  layout: default                  # box_start [130, 240, 90] (x, y, degrees), obstacles
                                   # [[330, 240, 10]] (discs x, y, r), goal [520, 240],
                                   # goal_line_x 520 [ours]; or two_obstacles, gap, rotated
  sensor_range: 150
  push_distance: 5
  push_rotation: 5                 # degrees
  substeps: 5                      # contact tests along a step [ours]
  weights: [0.6, 0.1, 0.1, 0.2]
  w_f: 1.0
  distance_scale: 2.5
  rotation_offset: 0.98
  collision_reward: -900
  goal_reward: 900
  max_steps: 500
  distance_input: false
train:                             # SPEC §1
  runs: 100
  episodes: 16000
  hidden: [16]
  buffer_size: 1000
  batch_size: 32
  gamma: 0.99
  lr: 0.001
  eps_init: 1.0
  eps_end: 0.005
  eps_steps: 100000
  target_update: 200
  loss: l2
  double_dqn: false
  device: cpu
  log_every: 500
  log_per_run: true
  checkpoint_every: 10000
  eval_every: 0                    # evaluation hooks off
  eval_team_sizes: []
  eval_noise: 0.1
  eval_sets: 10
  eval_episodes: 20
  out_dir: runs
