# The paper's open question on Sparse MountainCar: does relaxing GE's Gaussian return to a categorical
# one help? ge (Gaussian Z) against ge-categorical (C51's categorical Z, the same Gaussian q and
# eq. (7)), with c51 and noisynet for reference; both GE variants at the defaults (Gaussian
# prior, prior_scale 3 (hidden layers 0.3), its noise held 10 steps). Support: reward 1 at the goal, so returns lie in [0, 1]: 51 atoms on [0.0, 1.0].
# `ge-eval report` gives P(ge-categorical > ge) with a 95% CI.
# Full budget: 10 iterations of 20 episodes, 5 seeds.
name: categorical-sparse-mountaincar
description: GE with a Gaussian or a categorical return, Sparse MountainCar
env: {id: SparseMountainCar-v0}
agents:
  ge: {algorithm: ge}
  ge-categorical: {algorithm: ge-categorical, config: {v_min: 0.0, v_max: 1.0}}
  c51: {algorithm: c51, config: {v_min: 0.0, v_max: 1.0}}
  noisynet: {algorithm: noisynet}
seeds: 5
budget: {iterations: 10, episodes_per_iteration: 20, eval_episodes: 1}
metrics: {window: 20}
scales:
  quick:
    env: {kwargs: {max_episode_steps: 60}}
    seeds: 2
    budget: {iterations: 2, episodes_per_iteration: 3, eval_episodes: 1}
    metrics: {window: 3}
