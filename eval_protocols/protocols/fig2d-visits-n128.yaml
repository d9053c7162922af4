# Figure 2d: state-visit frequency of GE vs DQN within the first iteration of training on a
# chain of 128 states (the paper's text: "within the first 10 episodes"). The paper's claim:
# GE visits a much wider range of states than DQN. One iteration of 10 episodes.
name: fig2d-visits-n128
description: Figure 2d, state visits in the first 10 episodes, Chain MDP with 128 states
env: {id: ChainMDP-v0, kwargs: {n: 128}}
agents:
  ge-paper: {algorithm: ge-paper}  # the paper's Algorithm 2: flat prior, sigma 0.1, theta drawn each step
  dqn: {algorithm: dqn, config: {epsilon: 0.1}}
seeds: 20
budget: {iterations: 1, episodes_per_iteration: 10}
metrics: {window: 10, state_visits: true}
scales:
  quick: {seeds: 2, budget: {episodes_per_iteration: 3}, metrics: {window: 3}}
