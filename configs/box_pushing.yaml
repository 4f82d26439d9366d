# Box-pushing, the paper's setting (SPEC §2). Values marked [ours] in the spec are ours.
task: box_pushing
n_agents: 5
seed: 0
env:
  world_size: [600, 480]
  box_size: [225, 90]
  layout: default                  # box_start [130, 240, 90] (x, y, degrees), obstacles
                                   # [[330, 240, 10]] (discs x, y, r), goal [520, 240],
                                   # goal_line_x 520 [ours], walls at the edges; or
                                   # two_obstacles, gap, rotated, authors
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
  # How contact, the sensor and the reward are computed: the paper's text here; the authors'
  # implementation in box_pushing_authors.yaml (SPEC §2, its column).
  goal_test: outline               # or check_points
  collision_test: path             # or check_points
  check_points: [9, 3]
  wall_tolerance: 5                # with walls: points (the authors layout)
  sensor_obstacles: extent         # or centre
  sensor_heading: 0                # degrees from the box x-axis
  goal_bearing: box_to_goal        # or goal_in_box
  rotation_reward: goal_angle      # or heading
  goal_and_collision: collision    # or success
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
  target_update_unit: env          # what target_update counts: env steps, or updates (SPEC §1)
  learning_starts: 0               # warm-up env steps: no update, ε held (the authors': 2000)
  learn_every: 1                   # an update every k-th env step (the authors': 5)
  init: torch                      # or tf1: weights N(0, 0.3), biases 0.1 (the authors')
  greedy_max_steps: 0              # the greedy test's step limit (0: env.max_steps; authors' 201)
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
