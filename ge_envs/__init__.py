"""Gymnasium environments of "Exploration by Distributional RL" (Tang & Agrawal, IJCAI-18).

``import ge_envs`` registers every ID in ``ge_envs.ENV_IDS``; ``gym.make("ge_envs:ChainMDP-v0")``
works without the import.
"""

from ge_envs.bandit import GaussianBanditEnv
from ge_envs.chain_mdp import ChainMDPEnv, ChainMDPVectorEnv
from ge_envs.metrics import paper_metric
from ge_envs.registration import ENV_IDS, find_spec, register_all
from ge_envs.sparse import SPARSE_TASKS, SparseReward

__all__ = [
    "ENV_IDS",
    "SPARSE_TASKS",
    "ChainMDPEnv",
    "ChainMDPVectorEnv",
    "GaussianBanditEnv",
    "SparseReward",
    "find_spec",
    "paper_metric",
]

register_all()
