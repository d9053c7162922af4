# Figure 3b, Sparse MountainCar: the package's GE, the paper's GE, NoisyNet, DQN and Bootstrapped DQN at
# their defaults. The paper's claim: GE progresses faster than DQN and NoisyNet (on Sparse
# MountainCar, DQN and NoisyNet rarely reach the goal). Metric: the paper's (CartPole: episode
# length; MountainCar: 1 if the goal was reached; Acrobot: minus the length).
# Full budget: 40 iterations of 20 episodes (the paper's Figure 3 x axis spans tens of
# iterations), 10 seeds.
name: fig3b-sparse-mountaincar
description: Figure 3b, Sparse MountainCar
env: {id: SparseMountainCar-v0}
agents:
  ge: {algorithm: ge}  # the defaults: Gaussian prior, prior_scale 3 (hidden layers 0.3), sigma 0.01, its noise held 10 steps
  ge-paper: {algorithm: ge-paper}  # the paper's Algorithm 2: flat prior, sigma 0.1, theta drawn each step
  noisynet: {algorithm: noisynet}
  dqn: {algorithm: dqn, config: {epsilon: 0.1}}
  bdqn: {algorithm: bdqn}
seeds: 10
budget: {iterations: 40, episodes_per_iteration: 20, eval_episodes: 1}
metrics: {window: 20}
scales:
  quick:
    env: {kwargs: {max_episode_steps: 60}}
    seeds: 2
    budget: {iterations: 2, episodes_per_iteration: 3, eval_episodes: 1}
    metrics: {window: 3}
