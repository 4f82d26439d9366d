# Box-pushing on the paper's layout, small enough to show learning on a laptop's 2 cores:
# 16 runs of a team of 4 for 300 episodes of at most 150 steps, exploration over 20,000 steps.
# Every key left out takes the paper's value (see box_pushing.yaml).
task: box_pushing
n_agents: 4
seed: 0
env:
  max_steps: 150
train:
  runs: 16
  episodes: 300
  eps_end: 0.05
  eps_steps: 20000
  log_every: 200
