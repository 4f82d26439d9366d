# Which of the authors' differences from the paper's text make a team size "magic"? Starting
# from their implementation (box_pushing_authors), each variant reverts one difference alone to
# the text's value (SPEC §1-§2, the authors' columns); push_mean averages the team's pushes
# instead, and the old_* variants set back, alone or together, the two values of the authors'
# older code that their logged training does not have (C_d = 1, TF1's initialisation).
# `sosrl report` tables each variant's greedy score per team size and its change from the full
# variant (docs/studies.md#ablations-named-variants).
name: box_pushing_authors_ablation
base: box_pushing_authors
variants:
  full: {}
  text_weights:                    # R_dis 0.6, R_goal 0.2 (their goal and distance weights
    env.weights: [0.6, 0.1, 0.1, 0.2]   # swapped)
  old_distance_scale: {env.distance_scale: 1.0}   # old_code's C_d (their logs: 2.5)
  old_init: {train.init: tf1}                     # old_code's TF1 initialisation (logs: torch's)
  old_code:                        # both: box_pushing_authors before the parity with their logs
    env.distance_scale: 1.0
    train.init: tf1
  text_box: {env.box_size: [225, 90]}             # their 150 x 60
  text_layout: {env.layout: default}              # the text's world: edges for walls, the
                                                  # goal line at 520, a disc of r 10 at 330
  text_goal_test: {env.goal_test: outline}        # the outline along the step
  text_collision_test: {env.collision_test: path} # the outline along the step
  learn_every_step: {train.learn_every: 1}        # their update every 5th step
  no_warmup: {train.learning_starts: 0}           # their 2,000 random steps first
  target_in_env_steps: {train.target_update_unit: env}  # every 200 env steps, not updates
  text_test_cap: {train.greedy_max_steps: 0}      # the greedy test as long as an episode (501)
  push_mean: {env.push_scaling: mean}             # not a reversion: a bigger team no faster
  text:                            # every difference reverted at once: box_pushing, the
    env.layout: default            # paper's text (its 500-step episodes and 16,000-episode
    env.box_size: [225, 90]        # budget aside: the scales set the budget in env steps)
    env.weights: [0.6, 0.1, 0.1, 0.2]
    env.rotation_reward: goal_angle
    env.goal_test: outline
    env.collision_test: path
    env.sensor_obstacles: extent
    env.sensor_heading: 0
    env.goal_bearing: box_to_goal
    env.goal_and_collision: collision
    env.max_steps: 500
    train.learning_starts: 0
    train.learn_every: 1
    train.target_update_unit: env
    train.greedy_max_steps: 0
  # Smaller differences, in the paper scale only:
  text_sensor:                     # any point of the disc, from the box's length axis
    env.sensor_obstacles: extent
    env.sensor_heading: 0
    env.goal_bearing: box_to_goal
  text_rotation_reward: {env.rotation_reward: goal_angle}
  text_tie: {env.goal_and_collision: collision}
grid:
  variant: [full, text_weights, old_distance_scale, old_init, old_code, text_box, text_layout,
            text_goal_test, text_collision_test, learn_every_step, no_warmup, target_in_env_steps,
            text_test_cap, push_mean, text, text_sensor, text_rotation_reward, text_tie]
  n_agents: [1, 3, 5, 10]
eval:                              # the greedy score is the table's; a short noise test beside
  noise: [0.1]
  sets: 50
  episodes: 100
  max_steps: 201
scales:
  quick:
    grid:
      variant: [full, text_weights, learn_every_step]
      n_agents: [1, 5]
    overrides:
      train.runs: 8
      train.episodes: 5000
      train.env_steps: 8000
      train.learning_starts: 500
      train.eps_end: 0.05
      train.eps_steps: 4000
    eval:
      noise: [0.1]
      sets: 4
      episodes: 10
      max_steps: 201
  medium:           # thirteen variants and the text, 48 runs a cell (a SEM of at most about 7
    grid:           # points), 30,000 env steps a run: half the team-size study's
      variant: [full, text_weights, old_distance_scale, old_init, old_code, text_box,
                text_layout, text_goal_test, text_collision_test, learn_every_step, no_warmup,
                target_in_env_steps, text_test_cap, push_mean, text]
    overrides:
      train.runs: 48
      train.episodes: 10000
      train.env_steps: 30000
      train.eps_end: 0.05
      train.eps_steps: 15000
      train.compile: true
    eval:
      noise: [0.1]
      sets: 8
      episodes: 20
      max_steps: 201
  paper:
    overrides:
      train.runs: 100
      train.episodes: 8000
