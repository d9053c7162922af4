# What GE needs on Sparse CartPole: the package's GE with one of its two departures from the
# paper's Algorithm 2 taken back at a time, beside both and neither. The package's GE puts a
# Gaussian prior on theta (the paper's is flat) and holds theta's noise 10 steps (the paper draws
# a fresh theta every step); ge-paper also has the paper's sigma 0.1 (the package's: 0.01).
# Metric: the paper's (episode length).
# Full budget: 10 iterations of 20 episodes (the budget docs/ge-widths.md measured these choices
# at, on up to 16 seeds), 10 seeds (0-9, as Figure 3's).
name: ge-needs-sparse-cartpole
description: What GE needs on Sparse CartPole (prior and hold)
env: {id: SparseCartPole-v0}
agents:
  ge: {algorithm: ge}  # a Gaussian prior (prior_scale 3, hidden layers 0.3), sigma 0.01, noise held 10 steps
  ge-flat-prior: {algorithm: ge, config: {prior_scale: null}}  # the paper's flat prior, noise held 10 steps
  ge-every-step: {algorithm: ge, config: {resample: step}}  # the Gaussian prior, a fresh theta every step
  ge-paper: {algorithm: ge-paper}  # the paper's Algorithm 2: flat prior, sigma 0.1, theta drawn each step
seeds: 10
budget: {iterations: 10, episodes_per_iteration: 20, eval_episodes: 1}
metrics: {window: 20}
scales:
  quick:
    env: {kwargs: {max_episode_steps: 60}}
    seeds: 2
    budget: {iterations: 2, episodes_per_iteration: 3, eval_episodes: 1}
    metrics: {window: 3}
