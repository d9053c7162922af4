"""The optimizer step of phi (S, P): Adam's fused kernel or SGD, row by row where rates differ.

Each row of phi is one seed's parameters, and Adam and SGD are elementwise, so one step over all
rows is each seed's own step. Seeds of a sweep may differ in their step size (``learning_rate``
is a per-seed field): the rows of each step size then take the kernel's step apart, on views of
their rows, and each row's bits are those of its seed stepped alone (rows are padded to whole
SIMD blocks, ``ge_agents.networks``). ``scale_learning_rate`` gives the scale entries of phi
(rho, or sigma where a layer learns it directly) a step size of their own.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import torch
from torch.autograd.graph import increment_version

if TYPE_CHECKING:
    from ge_agents.networks import QNetwork


ADAM_DEFAULTS = {  # torch.optim.Adam's, as its state_dict writes them
    "betas": (0.9, 0.999),
    "eps": 1e-08,
    "weight_decay": 0,
    "amsgrad": False,
    "maximize": False,
    "foreach": None,
    "capturable": False,
    "differentiable": False,
    "fused": True,
    "decoupled_weight_decay": False,
}


class FusedAdam:
    """Adam on the one parameter phi: ``torch.optim.Adam(fused=True)``'s kernel, state and file.

    Each step is torch's fused Adam kernel on the same state as ``torch.optim.Adam.step`` (so
    the same bits), and ``state_dict`` / ``load_state_dict`` read and write its format, so an
    agent saved by either loads into the other. It is not a ``torch.optim.Optimizer``: making
    one imports ``torch._dynamo`` (1.6 s in a fresh process here, more on a busy machine),
    which every worker, ``ge-train`` and test process would pay for a kernel call.
    """

    def __init__(self, phi: torch.nn.Parameter, lr: float):
        self.param_groups = [{"params": [phi], "lr": lr, **ADAM_DEFAULTS}]
        self.state: dict[torch.Tensor, dict[str, torch.Tensor]] = {}

    @torch.no_grad()
    def step(self, learning_rates: Sequence[float] | None = None) -> None:
        """One Adam step of phi from its ``grad``; with ``learning_rates``, one per row (seed).

        Rows of each step size take the kernel's step apart, on views of their rows; Adam is
        elementwise, so each row's bits are those of its seed stepped alone. Rates all equal
        step at the group's ``lr``, as ``torch.optim.Adam`` does, so a schedule that sets
        ``param_groups[0]["lr"]`` takes effect.
        """
        group = self.param_groups[0]
        phi = group["params"][0]
        if phi not in self.state:  # as Adam.step makes it on first use
            self.state[phi] = {
                "step": torch.tensor(0.0, dtype=torch.float32),
                "exp_avg": torch.zeros_like(phi, memory_format=torch.preserve_format),
                "exp_avg_sq": torch.zeros_like(phi, memory_format=torch.preserve_format),
            }
        state = self.state[phi]
        state["step"].add_(1)
        rates = learning_rates or [group["lr"]] * phi.shape[0]
        if len(set(rates)) == 1:
            self._kernel(state, group["lr"])
            return
        rows_of: dict[float, list[int]] = {}
        for row, rate in enumerate(rates):
            rows_of.setdefault(rate, []).append(row)
        for rate, rows in rows_of.items():
            self._kernel(state, rate, rows)

    def _kernel(self, state: dict, lr: float, rows: list[int] | None = None) -> None:
        """Fused Adam's kernel at step size ``lr`` on phi, or on its rows ``rows``."""
        group = self.param_groups[0]
        phi = group["params"][0]
        tensors = (phi.data, phi.grad, state["exp_avg"], state["exp_avg_sq"])
        lists = [[t] for t in tensors] if rows is None else [[t[r] for r in rows] for t in tensors]
        beta1, beta2 = group["betas"]
        torch._fused_adam_(
            *lists,
            [],
            [state["step"]] * len(lists[0]),
            amsgrad=False,
            lr=lr,
            beta1=beta1,
            beta2=beta2,
            weight_decay=group["weight_decay"],
            eps=group["eps"],
            maximize=group["maximize"],
            grad_scale=None,
            found_inf=None,
        )

    def state_dict(self) -> dict:
        """``torch.optim.Adam.state_dict()``'s format: the one parameter is index 0."""
        group = {k: v for k, v in self.param_groups[0].items() if k != "params"}
        phi = self.param_groups[0]["params"][0]
        state = {0: dict(self.state[phi])} if phi in self.state else {}
        return {"state": state, "param_groups": [{**group, "params": [0]}]}

    def load_state_dict(self, state_dict: dict) -> None:
        """Restore what ``state_dict`` (this class's or ``torch.optim.Adam``'s) wrote."""
        (saved_group,) = state_dict["param_groups"]
        phi = self.param_groups[0]["params"][0]
        self.param_groups[0].update({k: v for k, v in saved_group.items() if k != "params"})
        self.state.clear()
        saved = state_dict["state"].get(0)
        if saved is not None:
            self.state[phi] = {
                "step": saved["step"].detach().clone().to(torch.float32),
                "exp_avg": saved["exp_avg"].detach().clone().to(phi.dtype),
                "exp_avg_sq": saved["exp_avg_sq"].detach().clone().to(phi.dtype),
            }


def make_optimizer(phi: torch.nn.Parameter, learning_rate: float, kind: str = "adam"):
    """Adam (``FusedAdam``: one kernel over phi), or plain SGD as Algorithm 2 writes it."""
    if kind == "sgd":
        return torch.optim.SGD([phi], lr=learning_rate)
    return FusedAdam(phi, learning_rate)


@torch.no_grad()
def network_step(
    optimizer: FusedAdam | torch.optim.SGD,
    network: QNetwork,
    learning_rates: Sequence[float] | None = None,
    scale_learning_rate: float | None = None,
) -> None:
    """One optimizer step of ``network.phi``, whose ``grad`` is set; rates one per row (seed).

    With ``scale_learning_rate`` the scale entries' step is scaled by scale_learning_rate / lr
    (Adam's step is proportional to its step size). Fused Adam writes phi without bumping its
    version counter, which keys the network's cached sigmas (``QNetwork.cached_params``), so the
    step bumps it.
    """
    phi, scale_lr = network.phi, scale_learning_rate
    rates = learning_rates or [optimizer.param_groups[0]["lr"]] * phi.shape[0]
    if scale_lr is None or set(rates) == {scale_lr} or not network.scale_sizes:
        optimizer_step(optimizer, rates)
    else:
        start = sum(network.loc_sizes)
        scales = phi[:, start : start + sum(network.scale_sizes)]
        before = scales.clone()
        optimizer_step(optimizer, rates)
        ratios = torch.tensor([[scale_lr / rate] for rate in rates], dtype=scales.dtype)
        scales.sub_(before).mul_(ratios).add_(before)
    increment_version(phi)


def optimizer_step(optimizer: FusedAdam | torch.optim.SGD, learning_rates: Sequence[float]):
    """One step of the optimizer's phi at step size ``learning_rates[s]`` for row s.

    SGD is phi <- phi - lr grad in place, row by row, the same bits as ``SGD.step``.
    """
    if isinstance(optimizer, FusedAdam):
        optimizer.step(learning_rates)
        return
    phi = optimizer.param_groups[0]["params"][0]
    for row, rate in enumerate(learning_rates):
        phi.data[row].add_(phi.grad[row], alpha=-rate)
