# Figure 4a, InvertedPendulum (dense reward): DDPG with Gaussian action noise vs DDPG with randomized critics (NoisyNet's, GE's).
# The paper's claim: on the dense tasks action noise progresses faster; on the sparse ones the
# randomized critics progress slightly faster. Metric: the return, as the paper plots.
# Full budget: 15 iterations of 20 episodes (300 episodes). Measured (REPRODUCTION.md): on the
# dense tasks every run's episodes shrink to a few steps once updates start, so its 300 episodes
# are only 1,200-19,000 steps, short of the tens of thousands DDPG needs to balance
# InvertedPendulum: these runs show the start of learning only.
name: fig4a-invertedpendulum
description: Figure 4a, InvertedPendulum (dense reward)
env: {id: InvertedPendulum-v5}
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
