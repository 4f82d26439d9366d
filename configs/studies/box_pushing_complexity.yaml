# Box-pushing, team size x task complexity: a heavy box of static friction k pushes
# (env.push_threshold, SPEC §2) for k = 0 (the paper's box, which one agent controls alone)
# to 3 (the box moves only when four agents push together). The report draws the quality of
# knowledge against team size, one curve per k, and the magic team size against k with its
# bootstrap interval: does the best team grow with the task?
name: box_pushing_complexity
base: box_pushing
grid:
  env.push_threshold: [0, 1, 2, 3]
  n_agents: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]
eval:
  noise: [0.1]
  team_sizes: []
  sets: 50
  episodes: 100
scales:
  quick:            # six cells, small budgets: the pipeline end to end, not a result
    grid:
      env.push_threshold: [0, 2]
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
  medium:           # the full grid, 16 runs x 30,000 env steps each (the step budget ends
    overrides:      # every run; an episode budget gave small teams ten times the updates of
                    # large ones), set where the curves flatten (docs/studies.md#the-medium-scale)
      env.max_steps: 150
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
