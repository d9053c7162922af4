"""Reference PyTorch agents of "Exploration by Distributional RL" (Tang & Agrawal, IJCAI-18).

DQN, NoisyNet, GE (Gauss exploration) and Bootstrapped DQN are instances of one learner
(Algorithm 1); ``make_agent(name, observation_space, action_space, config, seed)`` builds one.
"""

from ge_agents.algorithms import ALGORITHMS, Algorithm, load_agent, make_agent, resolve_config
from ge_agents.config import LearnerConfig
from ge_agents.learner import Learner

__all__ = [
    "ALGORITHMS",
    "Algorithm",
    "Learner",
    "LearnerConfig",
    "load_agent",
    "make_agent",
    "resolve_config",
]
