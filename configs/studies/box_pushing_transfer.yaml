# Box-pushing transfer matrix: networks trained with #Tr = 1..10 tested with #Ts = 1..10 at 10 %
# noise (the #Tr x #Ts heat map of the paper).
name: box_pushing_transfer
base: box_pushing
grid:
  n_agents: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]
eval:
  noise: [0.1]
  team_sizes: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]
  sets: 50
  episodes: 100
scales:
  quick:
    grid:
      n_agents: [3, 6]
    overrides:
      env.max_steps: 150
      train.runs: 6
      train.episodes: 200
      train.eps_end: 0.05
      train.eps_steps: 15000
    eval:
      team_sizes: [1, 3, 6, 9]
      sets: 6
      episodes: 20
  medium:           # every cell: 16 runs x 40,000 env steps each, the paper's 500-step limit,
    overrides:      # ε annealed over 15,000 steps: the team-size study's cells and tests
      train.runs: 16          # (docs/studies.md#the-medium-scale)
      train.episodes: 10000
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
