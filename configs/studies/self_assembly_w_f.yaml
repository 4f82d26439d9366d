# Self-assembly, rotation-reward sensitivity and "with vs without rotation reward":
# W_f in {0, 0.1, 1, 10, 100} x team sizes {1, 2, 4, 12, 24} (SPEC §1 table, §4).
name: self_assembly_w_f
base: self_assembly
grid:
  env.w_f: [0, 0.1, 1, 10, 100]
  n_agents: [1, 2, 4, 12, 24]
eval:
  noise: [0.1]
  sets: 100
  episodes: 100
scales:
  quick:
    grid:
      env.w_f: [0, 1]
      n_agents: [4]
    overrides:
      env.max_steps: 100
      train.runs: 4
      train.episodes: 60
      train.eps_end: 0.05
      train.eps_steps: 5000
    eval:
      sets: 4
      episodes: 10
  medium:           # 8 runs x 300 episodes of at most 100 steps, ε annealed over 4,000 steps.
    overrides:      # past where the returns flatten (docs/studies.md#the-medium-scale)
      env.max_steps: 100
      train.runs: 8
      train.episodes: 300
      train.eps_end: 0.05
      train.eps_steps: 4000
      train.compile: true
    eval:
      noise: [0.1]
      sets: 8
      episodes: 20
  paper:
    overrides:
      train.runs: 100
      train.episodes: 16000
