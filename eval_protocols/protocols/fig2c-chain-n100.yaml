# Figure 2c, Chain MDP with 100 states: the paper's GE, the package's GE, NoisyNet (two
# parameterizations), DQN and Bootstrapped DQN; the paper's claim:
# N=10 all solve; N=50 DQN makes no progress and GE converges faster than NoisyNet;
# N=100 DQN and NoisyNet are stuck while GE makes progress.
# Full budget: 30 iterations of 20 episodes (600 episodes; a prototype GE solved within 283),
# with one greedy evaluation episode per iteration (DQN's epsilon hides what it learned).
name: fig2c-chain-n100
description: Figure 2c, Chain MDP with 100 states
env: {id: ChainMDP-v0, kwargs: {n: 100}}
agents:
  ge-paper: {algorithm: ge-paper}  # the paper's Algorithm 2: flat prior, sigma 0.1, theta drawn each step
  ge: {algorithm: ge}  # the package's GE: Gaussian priors, the noise held 10 steps
  noisynet: {algorithm: noisynet}  # Fortunato et al.'s: independent noise, stds learned directly
  noisynet-ge: {algorithm: noisynet, config: {noise: ge}}  # the paper's NoisyNet: softplus(rho) stds, as GE's
  dqn: {algorithm: dqn, config: {epsilon: 0.1}}
  bdqn: {algorithm: bdqn}
seeds: 20  # lucky starts (the untrained greedy policy reaches the far end) are 20-60% of runs
budget: {iterations: 30, episodes_per_iteration: 20, eval_episodes: 1}
metrics: {window: 20}
scales:
  quick: {seeds: 2, budget: {iterations: 2, episodes_per_iteration: 5}, metrics: {window: 5}}
