# Box-pushing, rotation-reward sensitivity: W_f in {0, 0.1, 1, 10, 100} x team sizes 1-10.
name: box_pushing_w_f
base: box_pushing
grid:
  env.w_f: [0, 0.1, 1, 10, 100]
  n_agents: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]
eval:
  noise: [0.1]
  sets: 50
  episodes: 100
scales:
  quick:
    grid:
      env.w_f: [0, 10]
      n_agents: [2, 4]
    overrides:
      env.max_steps: 150
      train.runs: 6
      train.episodes: 200
      train.eps_end: 0.05
      train.eps_steps: 15000
    eval:
      sets: 6
      episodes: 20
  medium:           # the team-size study's medium budget (40,000 env steps a run, ε annealed
    overrides:      # over 15,000 steps) with 8 runs a cell: the five W_f cells of a team size
      train.runs: 8           # train as one (packed; docs/studies.md#the-medium-scale)
      train.episodes: 10000
      train.env_steps: 40000
      train.eps_end: 0.05
      train.eps_steps: 15000
      train.compile: true
    eval:
      noise: [0.1]
      sets: 8
      episodes: 50
  paper:
    overrides:
      train.runs: 100
      train.episodes: 16000
