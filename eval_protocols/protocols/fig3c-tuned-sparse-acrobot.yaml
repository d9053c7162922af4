# Figure 3c, Sparse Acrobot, each agent tuned the way the paper tunes ("a fairly exhaustive grid
# search") with the same tuning budget for every agent: 8 grid points x 5 tuning seeds
# (100-104, never reported), then 10 seeds at the chosen point. Each grid crosses the learning
# rate (the paper's 1e-3, 1e-4) with the agent's own exploration parameters: the package's GE
# rho (initial weight std softplus(rho): -7 -> 9e-4, -4 -> 0.018) and how long acting holds its
# noise (10 steps, the default, or 20: its best on Sparse MountainCar alone, docs/ge-widths.md);
# the paper's GE rho and sigma; NoisyNet rho; DQN epsilon; Bootstrapped DQN the number of heads
# and the probability that a head trains on a transition. Choice: the highest mean final
# windowed training metric.
# Full budget: 10 iterations of 20 episodes per run; 200 tuning runs and 50 evaluation runs.
name: fig3c-tuned-sparse-acrobot
description: Figure 3c, Sparse Acrobot, each agent tuned
env: {id: SparseAcrobot-v0}
agents:
  ge: {algorithm: ge}  # the defaults (Gaussian prior, prior_scale 3 (hidden layers 0.3)) at each tuned point
  ge-paper: {algorithm: ge-paper}  # the paper's Algorithm 2 (flat prior, theta drawn each step) at each tuned point
  noisynet: {algorithm: noisynet}
  dqn: {algorithm: dqn}
  bdqn: {algorithm: bdqn}
seeds: 10
budget: {iterations: 10, episodes_per_iteration: 20, eval_episodes: 1}
metrics: {window: 20}
tune:
  seeds: [100, 101, 102, 103, 104]
  grid:  # 8 points each
    ge: {learning_rate: [1.0e-3, 1.0e-4], rho: [-7.0, -4.0], resample: [10, 20]}
    ge-paper: {learning_rate: [1.0e-3, 1.0e-4], rho: [-7.0, -4.0], sigma: [0.1, 0.01]}
    noisynet: {learning_rate: [1.0e-3, 1.0e-4], rho: [-10.0, -7.0, -4.0, -1.0]}
    dqn: {learning_rate: [1.0e-3, 1.0e-4], epsilon: [0.02, 0.05, 0.1, 0.2]}
    bdqn: {learning_rate: [1.0e-3, 1.0e-4], num_heads: [5, 10], mask_prob: [0.5, 1.0]}
  select: highest-final-mean
scales:
  quick:
    env: {kwargs: {max_episode_steps: 60}}
    seeds: 2
    budget: {iterations: 2, episodes_per_iteration: 3, eval_episodes: 1}
    metrics: {window: 3}
    tune:
      seeds: [100]
      grid:  # 2 points each
        ge: {learning_rate: [1.0e-3], rho: [-4.0, -1.0], resample: [10]}
        ge-paper: {learning_rate: [1.0e-3], rho: [-4.0], sigma: [0.1, 0.01]}
        noisynet: {learning_rate: [1.0e-3], rho: [-4.0, -1.0]}
        dqn: {learning_rate: [1.0e-3], epsilon: [0.05, 0.2]}
        bdqn: {learning_rate: [1.0e-3], num_heads: [10], mask_prob: [0.5, 1.0]}
