# Figure 4c, Sparse InvertedPendulum: DDPG with Gaussian action noise vs DDPG with randomized critics (NoisyNet's, GE's).
# The paper's claim: on the dense tasks action noise progresses faster; on the sparse ones the
# randomized critics progress slightly faster. Metric: the episode length, as the paper plots.
# Full budget: 15 iterations of 20 episodes (300 episodes; measured: 1,300-110,000 steps per run
# on the sparse pendulums, and a balanced episode lasts 1,000 steps).
name: fig4c-sparse-invertedpendulum
description: Figure 4c, Sparse InvertedPendulum
env: {id: SparseInvertedPendulum-v0}
agents:
  ddpg-ge: {algorithm: ddpg-ge}  # the defaults: Gaussian prior, prior_scale 3 (hidden layers 0.3), sigma 0.01
  ddpg-noisynet: {algorithm: ddpg-noisynet}
  ddpg: {algorithm: ddpg}  # Gaussian action noise, std 0.1 of the action range's half
seeds: 10
budget: {iterations: 15, episodes_per_iteration: 20, eval_episodes: 1}
metrics: {window: 20}
scales:
  quick:
    env: {kwargs: {max_episode_steps: 50}}
    seeds: 2
    budget: {iterations: 2, episodes_per_iteration: 3, eval_episodes: 1}
    metrics: {window: 3}
