"""The standard evaluation protocol of ge-exploration.

Protocol files (``spec``), the seed schedule (``seeds``), the runner (``runner``), the result
schema (``results``), metrics (``metrics``), plots (``plots``), reports and the ``ge-eval`` CLI.
"""

from eval_protocols.runner import run_protocol
from eval_protocols.spec import Protocol, ProtocolError, load

__all__ = ["Protocol", "ProtocolError", "load", "run_protocol"]
