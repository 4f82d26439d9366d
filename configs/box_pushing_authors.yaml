# Box-pushing as the authors' public implementation has it (SPEC §1 and §2, the "authors'
# implementation" columns; docs/box_pushing.md#the-authors-implementation): where it differs
# from the paper's text, each difference is one key below, and setting that key back to the
# text's value reverts that difference alone (the ablation study does so one at a time).
# C_d and the initialisation are those of the authors' logged training (their PyTorch port,
# N = 5, seeds 1-100), which this preset reproduces window by window (docs/box_pushing.md,
# "Parity with the authors' logs"); their older code's values (C_d = 1, TF1's initialisers)
# are the ablation's variant old_code.
task: box_pushing
n_agents: 5
seed: 0
env:
  layout: authors                  # box upright at (120, 240); obstacle (270, 240), r 15; goal
                                   # point (450, 240), line x 465; 160 sampled wall points: a
                                   # left wall, a funnel and a corridor open at its far end
  box_size: [150, 60]              # text: 225 x 90
  weights: [0.2, 0.1, 0.1, 0.6]    # w1..w4 of R_dis, R_rot, R_col, R_goal; text: 0.6, .., 0.2
  distance_scale: 2.5              # C_d, as the text and their logged training (old code: 1)
  rotation_reward: heading         # R_rot = cos(Δθ) - 0.98 of the box's own turn
  goal_test: check_points          # any of 24 perimeter points beyond x = 465, end pose only
  collision_test: check_points     # a point within 15 px of the obstacle's centre or 5 px of a
                                   # wall point, end pose only
  check_points: [9, 3]
  wall_tolerance: 5.0
  sensor_obstacles: centre         # the sensor sees the obstacle's centre only
  sensor_heading: -90              # sectors and goal angle from the box's width axis
  goal_bearing: goal_in_box        # s9 from the goal's direction in the box frame
  goal_and_collision: success      # a step that does both is a success paid both rewards
  max_steps: 501                   # the authors stop an episode after more than 500 steps
train:
  runs: 100
  episodes: 8000                   # text: 16,000
  learning_starts: 2000            # random steps before the first update; ε falls after them
  learn_every: 5                   # one update of every network every 5th env step
  target_update: 200               # a target copy every 200 updates (1,000 env steps)
  target_update_unit: update
  init: torch                      # as their logged training (old code: tf1, N(0, 0.3), 0.1)
  greedy_max_steps: 201            # the greedy test's episode: at most 201 steps
  eps_init: 1.0
  eps_end: 0.005
  eps_steps: 100000
