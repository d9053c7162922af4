# What the hidden layers' prior does on Sparse Acrobot: the package's GE (a prior of c = 0.3 on
# the hidden layers, c = 3 on the output layer) beside one prior of c = 3 for every layer
# (hidden_prior_scale: null, the package's earlier default) and DQN. The training log keeps each
# hidden layer's share of dead units (no unit active on the last 2,000 stored states under the mean
# theta) beside the widths. Metric: the paper's (minus the length).
# Full budget: 10 iterations of 20 episodes, 10 seeds (0-9), as ge-needs-sparse-acrobot's (its
# ge runs are these ge runs).
name: ge-hidden-prior-sparse-acrobot
description: What GE's hidden-layer prior does on Sparse Acrobot (dead units)
env: {id: SparseAcrobot-v0}
agents:
  ge: {algorithm: ge}  # hidden layers c = 0.3, output layer c = 3, sigma 0.01, noise held 10 steps
  ge-one-prior: {algorithm: ge, config: {hidden_prior_scale: null}}  # c = 3 for every layer
  dqn: {algorithm: dqn, config: {epsilon: 0.1}}
seeds: 10
budget: {iterations: 10, episodes_per_iteration: 20, eval_episodes: 1}
metrics: {window: 20}
scales:
  quick:
    env: {kwargs: {max_episode_steps: 60}}
    seeds: 2
    budget: {iterations: 2, episodes_per_iteration: 3, eval_episodes: 1}
    metrics: {window: 3}
