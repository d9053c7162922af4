# The paper's open question, on the Chain MDP with 100 states: does relaxing GE's Gaussian return
# to a categorical one help? ge (Gaussian Z) against ge-categorical (C51's categorical Z, the
# same Gaussian q and eq. (7)), with c51 and noisynet for reference. Both GE variants use the
# paper's flat prior, as the Figure 2 protocols do: the question is about the
# paper's GE. Support: the chain pays at most 1 a step and bootstraps through its time limit, so
# returns lie in [0, 1 / (1 - gamma)] = [0, 100]: 51 atoms on [0, 100].
# `ge-eval report` gives P(ge-categorical > ge) with a 95% CI.
# Full budget: 30 iterations of 20 episodes, 1 greedy eval episode per iteration, 10 seeds.
name: categorical-chain-n100
description: GE with a Gaussian or a categorical return, Chain MDP with 100 states
env: {id: ChainMDP-v0, kwargs: {n: 100}}
agents:
  ge: {algorithm: ge-paper}  # the paper's Algorithm 2 exactly: flat prior, sigma 0.1, theta drawn each step
  ge-categorical: {algorithm: ge-categorical-paper, config: {v_min: 0.0, v_max: 100.0}}  # flat prior, theta drawn each step
  c51: {algorithm: c51, config: {v_min: 0.0, v_max: 100.0}}
  noisynet: {algorithm: noisynet}
seeds: 10
budget: {iterations: 30, episodes_per_iteration: 20, eval_episodes: 1}
metrics: {window: 20}
scales:
  quick:
    seeds: 2
    budget: {iterations: 2, episodes_per_iteration: 3, eval_episodes: 1}
    metrics: {window: 3}
