# Self-assembly, small enough for 2 cores in a few minutes: 8 runs of a team of 4 for 100
# episodes of at most 150 steps (torch back-end). Keys left out take the paper's values.
task: self_assembly
n_agents: 4
seed: 0
env:
  max_steps: 150
train:
  runs: 8
  episodes: 100
  hidden: [64, 128]
  eps_end: 0.05
  eps_steps: 10000
  log_every: 200
