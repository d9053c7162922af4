"""The standard evaluation protocol of ge-exploration.

Protocol files (``spec``), the seed schedule (``seeds``), the runner (``runner``), the result
schema (``results``), metrics (``metrics``), plots (``plots``), reports and the ``ge-eval`` CLI.
"""

__all__ = ["Protocol", "ProtocolError", "load", "run_protocol"]


def __getattr__(name: str):
    """Import the public names on first use (the CLI's --help should not wait for torch)."""
    if name == "run_protocol":
        from eval_protocols.runner import run_protocol

        return run_protocol
    if name in ("Protocol", "ProtocolError", "load"):
        from eval_protocols import spec

        return getattr(spec, name)
    raise AttributeError(f"module 'eval_protocols' has no attribute {name!r}")
