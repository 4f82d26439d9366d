# Box-pushing, team size x layout (env.layout, SPEC §2): the default way past a small disc, two
# larger discs, a gap narrower than the box is long (it must be turned flat to pass) and a
# rotated start. The report draws the quality of knowledge against team size, one curve per
# layout, and the magic team size per layout with its bootstrap interval.
name: box_pushing_complexity_layouts
base: box_pushing
grid:
  env.layout: [default, two_obstacles, gap, rotated]
  n_agents: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]
eval:
  noise: [0.1]
  team_sizes: []
  sets: 50
  episodes: 100
scales:
  quick:            # six cells, small budgets: the pipeline end to end, not a result
    grid:
      env.layout: [default, gap]
      n_agents: [1, 3, 5]
    overrides:
      env.max_steps: 150
      train.runs: 8
      train.episodes: 150
      train.eps_end: 0.05
      train.eps_steps: 10000
    eval:
      noise: [0.1]
      team_sizes: []
      sets: 8
      episodes: 20
  medium:           # the complexity study's medium budget: 16 runs x 30,000 env steps of
    overrides:      # episodes of at most 150 steps, ε annealed over 10,000 steps (estimated,
      env.max_steps: 150      # not timed: layouts do not pack; docs/studies.md#the-medium-scale)
      train.runs: 16
      train.episodes: 10000
      train.env_steps: 30000
      train.eps_end: 0.05
      train.eps_steps: 10000
      train.compile: true
    eval:
      noise: [0.1]
      team_sizes: []
      sets: 16
      episodes: 50
  paper:
    overrides:
      train.runs: 100
      train.episodes: 16000
