# Figure 3d: the states (position, velocity) that GE and DQN visit on Sparse MountainCar after
# 10 and 30 iterations. Iterations are counted from 0 in result files, so these are the
# iterations numbered 10 and 30 in the figure (9 and 29 here). The paper's claim: GE covers
# far more of the state space; DQN stays near the valley.
name: fig3d-mountaincar-visits
description: Figure 3d, visit trajectories on Sparse MountainCar after 10 and 30 iterations
env: {id: SparseMountainCar-v0}
agents:
  ge: {algorithm: ge}  # the defaults: Gaussian prior, prior_scale 3 (hidden layers 0.3), sigma 0.01, its noise held 10 steps
  dqn: {algorithm: dqn, config: {epsilon: 0.1}}
seeds: 5
budget: {iterations: 30, episodes_per_iteration: 20}
metrics: {window: 20, trajectories: {iterations: [9, 29]}}
scales:
  quick:
    env: {kwargs: {max_episode_steps: 60}}
    seeds: 2
    budget: {iterations: 2, episodes_per_iteration: 2}
    metrics: {window: 2, trajectories: {iterations: [0, 1]}}
