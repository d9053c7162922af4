# Figure 3c, Sparse Acrobot, each agent tuned: GE, NoisyNet and DQN, each tuned the way the paper tunes ("a fairly exhaustive grid
# search"), on tuning seeds 100-104 that are never reported, then evaluated at the chosen point
# on seeds 0-4. Grids: the learning rate (the paper's 1e-3, 1e-4) and each agent's exploration
# parameters: GE rho (initial weight std softplus(rho): -7 -> 9e-4, -4 -> 0.018, -1 -> 0.31),
# sigma and how long acting holds theta (every step as Algorithm 2, the default 10 steps, or 20:
# GE's best on Sparse MountainCar alone, docs/ge-widths.md); NoisyNet rho; DQN epsilon. Choice: the highest mean final windowed training metric.
# Full budget: 10 iterations of 20 episodes per run; 180 tuning runs and 15 evaluation runs.
name: fig3c-tuned-sparse-acrobot
description: Figure 3c, Sparse Acrobot, each agent tuned
env: {id: SparseAcrobot-v0}
agents:
  ge: {algorithm: ge}  # the defaults (Gaussian prior, prior_scale 3 (hidden layers 0.3)) at each tuned point
  noisynet: {algorithm: noisynet}
  dqn: {algorithm: dqn}
seeds: 5
budget: {iterations: 10, episodes_per_iteration: 20, eval_episodes: 1}
metrics: {window: 20}
tune:
  seeds: [100, 101, 102, 103, 104]
  grid:
    ge: {learning_rate: [1.0e-3, 1.0e-4], rho: [-7.0, -4.0], sigma: [0.1, 0.01], resample: [step, 10, 20]}
    noisynet: {learning_rate: [1.0e-3, 1.0e-4], rho: [-7.0, -4.0, -1.0]}
    dqn: {learning_rate: [1.0e-3, 1.0e-4], epsilon: [0.05, 0.1, 0.2]}
  select: highest-final-mean
scales:
  quick:
    env: {kwargs: {max_episode_steps: 60}}
    seeds: 2
    budget: {iterations: 2, episodes_per_iteration: 3, eval_episodes: 1}
    metrics: {window: 3}
    tune:
      seeds: [100]
      grid:
        ge: {learning_rate: [1.0e-3], rho: [-4.0, -1.0], sigma: [0.01], resample: [step, 20]}
        noisynet: {learning_rate: [1.0e-3], rho: [-4.0, -1.0]}
        dqn: {learning_rate: [1.0e-3], epsilon: [0.05, 0.2]}
