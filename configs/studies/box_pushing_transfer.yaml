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
  medium:           # every cell: 16 runs x 3,000 episodes with the paper's 500-step limit and
    overrides:      # ε annealed over 15,000 steps (a team of 10 plays 3,000 episodes in about
      train.runs: 16          # 30,000 steps); about two hours on 2 cores with --cluster local
      train.episodes: 3000    # (estimated, not timed: docs/studies.md#the-medium-scale)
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
