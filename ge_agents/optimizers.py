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


def make_optimizer(phi: torch.nn.Parameter, learning_rate: float, kind: str = "adam"):
    """Adam (fused: one kernel over phi), or plain SGD as Algorithm 2 writes it (``sgd``)."""
    if kind == "sgd":
        return torch.optim.SGD([phi], lr=learning_rate)
    return torch.optim.Adam([phi], lr=learning_rate, fused=True)


@torch.no_grad()
def network_step(
    optimizer: torch.optim.Optimizer,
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
        optimizer_step(optimizer, phi, rates)
    else:
        start = sum(network.loc_sizes)
        scales = phi[:, start : start + sum(network.scale_sizes)]
        before = scales.clone()
        optimizer_step(optimizer, phi, rates)
        ratios = torch.tensor([[scale_lr / rate] for rate in rates], dtype=scales.dtype)
        scales.sub_(before).mul_(ratios).add_(before)
    increment_version(phi)


def optimizer_step(
    optimizer: torch.optim.Optimizer,
    phi: torch.nn.Parameter,
    learning_rates: Sequence[float] | None = None,
) -> None:
    """``optimizer.step()`` for the one parameter phi, calling fused Adam's kernel directly.

    The same kernel on the same state as ``torch.optim.Adam.step`` (so the same bits, and
    ``state_dict`` is untouched), without the optimizer's Python wrapper, which costs more than
    the kernel on one seed. The first step (state not yet made) and any other optimizer or
    option go through ``step()``. With ``learning_rates`` (one per row of phi, not all equal)
    the rows of each step size take their step apart (``_per_row_step``). SGD is always
    phi <- phi - lr grad in place, row group by row group, the same bits either way.
    """
    rates = learning_rates or [optimizer.param_groups[0]["lr"]] * phi.shape[0]
    if isinstance(optimizer, torch.optim.SGD) or len(set(rates)) > 1:
        _per_row_step(optimizer, phi, rates)
        return
    state, group = optimizer.state.get(phi), optimizer.param_groups[0]
    plain_fused_adam = (
        isinstance(optimizer, torch.optim.Adam)
        and group["fused"]
        and not (group["amsgrad"] or group["capturable"] or group["differentiable"])
        and not group.get("decoupled_weight_decay", False)
        and not isinstance(group["lr"], torch.Tensor)
    )
    if not state or not plain_fused_adam:
        optimizer.step()
        return
    state["step"].add_(1)
    _fused_adam(group, state, group["lr"])


def _fused_adam(group: dict, state: dict, lr: float, rows: list[int] | None = None) -> None:
    """Fused Adam's kernel at step size ``lr`` on phi, or on its rows ``rows`` (views of each)."""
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


def _per_row_step(optimizer: torch.optim.Optimizer, phi: torch.nn.Parameter, rates) -> None:
    """One step in which row s of phi (a seed) moves with step size ``rates[s]``.

    Adam and SGD are elementwise, so each group of rows with one step size takes the kernel's
    step on views of its rows. Adam's state is made as ``Adam.step`` makes it on first use.
    """
    groups: dict[float, list[int]] = {}
    for row, rate in enumerate(rates):
        groups.setdefault(rate, []).append(row)
    if isinstance(optimizer, torch.optim.SGD):
        for rate, rows in groups.items():
            for row in rows:
                phi.data[row].add_(phi.grad[row], alpha=-rate)
        return
    group, state = optimizer.param_groups[0], optimizer.state[phi]
    if not state:
        state["step"] = torch.tensor(0.0, dtype=torch.float32)
        state["exp_avg"] = torch.zeros_like(phi, memory_format=torch.preserve_format)
        state["exp_avg_sq"] = torch.zeros_like(phi, memory_format=torch.preserve_format)
    state["step"].add_(1)
    for rate, rows in groups.items():
        _fused_adam(group, state, rate, rows)
