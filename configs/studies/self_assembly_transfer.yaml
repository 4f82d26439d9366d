# Self-assembly transfer matrix: #Tr x #Ts at 10 % noise, every run's network set.
name: self_assembly_transfer
base: self_assembly
grid:
  n_agents: [4, 12, 24, 40]
eval:
  noise: [0.1]
  team_sizes: [4, 8, 12, 16, 20, 24, 28, 32, 36, 40]
  sets: 100
  episodes: 100
scales:
  quick:
    grid:
      n_agents: [4, 8]
    overrides:
      env.max_steps: 100
      train.runs: 4
      train.episodes: 60
      train.eps_end: 0.05
      train.eps_steps: 5000
    eval:
      team_sizes: [4, 8, 12]
      sets: 4
      episodes: 10
  medium:           # 8 runs x 500 episodes of at most 100 steps, ε annealed over 4,000 steps:
    overrides:      # well past where the returns flatten, for the transfer matrix's
      env.max_steps: 100      # settled networks (docs/studies.md#the-medium-scale)
      train.runs: 8
      train.episodes: 500
      train.eps_end: 0.05
      train.eps_steps: 4000
      train.compile: true
    eval:
      noise: [0.1]
      team_sizes: [4, 8, 12, 16, 20, 24, 28, 32, 36, 40]
      sets: 8
      episodes: 20
  paper:
    overrides:
      train.runs: 100
      train.episodes: 16000
