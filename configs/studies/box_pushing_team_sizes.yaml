# Box-pushing, team sizes 1-10: learning stability, quality of knowledge, the "magic" team size,
# and transfer of every trained size to every test size at 10 % noise (SPEC §4).
name: box_pushing_team_sizes
base: box_pushing
grid:
  n_agents: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]
eval:
  noise: [0.1]
  team_sizes: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]
  sets: 50
  episodes: 100
scales:
  quick:            # three cells: learning visible, small enough for a laptop
    grid:
      n_agents: [2, 4, 6]
    overrides:
      env.max_steps: 150
      train.runs: 8
      train.episodes: 200
      train.eps_end: 0.05
      train.eps_steps: 15000
    eval:
      noise: [0.1]
      team_sizes: [1, 2, 3, 4, 5, 6, 7, 8]
      sets: 8
      episodes: 30
  medium:           # every cell: 16 runs x 40,000 env steps each, the paper's 500-step limit,
    overrides:      # ε annealed over 15,000 steps; a step budget, so that every team gets the
      train.runs: 16          # same updates, set past where the curves flatten (wall time and
      train.episodes: 10000   # curves: docs/studies.md#the-medium-scale)
      train.env_steps: 40000
      train.eps_end: 0.05
      train.eps_steps: 15000
      train.compile: true
    eval:
      noise: [0.1]
      team_sizes: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]
      sets: 16
      episodes: 50
  paper:
    overrides:
      train.runs: 100
      train.episodes: 16000
