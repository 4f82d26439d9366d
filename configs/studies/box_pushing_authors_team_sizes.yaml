# The authors' implementation of box-pushing (box_pushing_authors, SPEC §1-§2, their columns),
# team sizes 1-10: learning stability, quality of knowledge, the "magic" team size, and the
# transfer of every trained size to every test size, tested as the authors test (episodes of at
# most 201 steps; the best half of the runs by their own score at 10 % noise: eval.select best).
name: box_pushing_authors_team_sizes
base: box_pushing_authors
grid:
  n_agents: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]
eval:
  noise: [0.1, 0.3, 0.5]
  team_sizes: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]
  select: best
  sets: 50
  episodes: 500
  max_steps: 201
scales:
  quick:            # three cells, small enough for 2 cores
    grid:
      n_agents: [1, 3, 5]
    overrides:
      train.runs: 8
      train.episodes: 5000
      train.env_steps: 8000
      train.learning_starts: 500
      train.eps_end: 0.05
      train.eps_steps: 4000
    eval:
      noise: [0.1]
      team_sizes: [1, 3, 5]
      select: best
      sets: 4
      episodes: 20
      max_steps: 201
  medium:           # every cell with 48 runs (a SEM of at most about 7 points on the greedy
    overrides:      # score), 60,000 env steps a run, ε down to 0.05 by step 22,000
      train.runs: 48
      train.episodes: 10000
      train.env_steps: 60000
      train.eps_end: 0.05
      train.eps_steps: 20000
      train.compile: true
    eval:
      noise: [0.1]
      team_sizes: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]
      select: best
      sets: 24
      episodes: 30
      max_steps: 201
  paper:            # the authors': 100 runs of 8,000 episodes, the best 50 reported; compiled,
    overrides:      # and each cell's finished runs dropped as they finish (train.drop_finished)
      train.runs: 100
      train.episodes: 8000
      train.compile: true
