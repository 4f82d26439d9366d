# Is the "magic" team size a property of the task or of independent learning? The authors'
# implementation of box-pushing (box_pushing_authors, where one agent learns worse than a team)
# trained by each learner of SPEC §1 "Learners": independent Q-learning (iql, the paper's),
# value decomposition (vdn: one TD error of the team's summed value; qmix: the team value
# mixed by a monotonic network of the box's sensor) and one network per run shared by its agents
# (shared). Every learner's trained agents act on their own networks alone in every test.
# `sosrl report` draws the quality of knowledge of every learner in one figure and tables the
# best team size of each (docs/studies.md#learners-does-the-magic-team-size-move-with-the-learner).
name: box_pushing_learners
base: box_pushing_authors
grid:
  train.learner: [iql, vdn, qmix, shared]
  n_agents: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]
eval:                              # the greedy score is the figure's; a short noise test beside
  noise: [0.1]
  sets: 50
  episodes: 100
  max_steps: 201
scales:
  quick:                           # two team sizes per learner, small enough for 2 cores
    grid:
      n_agents: [1, 3]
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
  medium:           # the ablation's medium budget: 48 runs a cell (a SEM of at most about 7
    overrides:      # points), 30,000 env steps a run, at every team size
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
