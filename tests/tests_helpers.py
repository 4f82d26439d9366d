"""Settings shared by several test modules."""

EASY_LAYOUT = [
    "n_agents=2",
    "env.obstacles=[]",
    "env.box_start=[130, 240, 0]",
    "env.goal=[330, 240]",
    "env.goal_line_x=330",
    "env.max_steps=60",
    "train.eps_end=0.05",
    "train.eps_steps=3000",
    "train.log_every=100",
]
"""No obstacle and the goal line 87.5 px away: a team of two learns it in ~150 episodes."""
