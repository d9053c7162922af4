# Figure 5, GE's sensitivity to rho and sigma on Sparse CartPole. The paper's claim: GE's
# performance is not monotonic in rho and sigma. The grid spans the paper's search ranges
# (rho in [-10, -1], log10 sigma in [-8, -1]) with 4 x 4 points: rho -10, -7, -4, -1 (the
# initial weight std softplus(rho): 4.5e-5, 9.1e-4, 0.018, 0.31) and sigma 1e-8, 1e-5, 1e-3,
# 1e-1. GE is the paper's (flat prior, prior_scale null), as the figure studies it; the
# sensitivity figure plots each grid point's final windowed episode length with a 95% CI.
# Full budget: 10 iterations of 20 episodes, 5 seeds (the budget GE's defaults were chosen at).
name: fig5-ge-hparams-sparse-cartpole
description: Figure 5, GE's rho and sigma on Sparse CartPole
env: {id: SparseCartPole-v0}
agents:
  ge: {algorithm: ge-paper}  # the grid sets sigma
seeds: 5
budget: {iterations: 10, episodes_per_iteration: 20, eval_episodes: 1}
metrics: {window: 20}
grid:
  ge: {rho: [-10.0, -7.0, -4.0, -1.0], sigma: [1.0e-8, 1.0e-5, 1.0e-3, 1.0e-1]}
scales:
  quick:
    env: {kwargs: {max_episode_steps: 40}}
    seeds: 2
    budget: {iterations: 2, episodes_per_iteration: 3, eval_episodes: 1}
    metrics: {window: 3}
    grid:
      ge: {rho: [-7.0, -1.0], sigma: [1.0e-5, 1.0e-1]}
