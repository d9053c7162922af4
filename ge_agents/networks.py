"""The Q network: a ReLU MLP of posterior layers, batched over seeds, with K output heads.

All of phi lives in one parameter of shape (S, P): row s is seed s's phi, as in the paper's
notation, laid out as every layer's location entries, then every layer's scale entries, then
zero padding. The layers read views of it. This shape is what makes the network fast and exact:

- the optimizer step is one fused kernel, the target copy one copy, and one ``softplus`` maps
  all the rhos of a forward pass to sigmas, which the entropy H(q) and the prior term reuse;
- one ``split`` per pass (not a slice per entry) keeps the backward pass to a few concatenations;
- seeds stay apart bit for bit: elementwise kernels run SIMD code on whole blocks and scalar code
  on a tensor's tail, which round differently (Adam's fused kernel, exp, log), so each row is
  padded to a multiple of ``ROW_ALIGNMENT`` entries and a seed's entries sit at the same block
  positions whatever its place in the batch (with one torch thread, as the package runs);
- a batched product with one output column is a matrix-vector product for one seed and a batch
  of matrix products for several, which round differently, so a network with one output (a
  critic, a one-dimensional actor) computes a second one that nothing reads
  (``MIN_OUTPUT_WIDTH``): its weights get no data gradient, only the prior's.

The fresh normals of a ``SAMPLE`` pass are drawn for all layers in one call per seed.

Training runs without autograd: ``sample_forward`` keeps each layer's saved tensors, and
``sample_backward`` chains the layers' hand-derived gradients (``ge_agents.posteriors``), the
ReLUs', the scale transform's and the KL term's into a preallocated gradient of phi. The sigmas
of a phi are computed once (``cached_params``) and reused by acting and the gradient step until
phi changes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import torch
from torch import nn

from ge_agents import fused
from ge_agents.posteriors import (
    DiracLinear,
    GaussianLinear,
    GroupedLinear,
    Noise,
    Params,
    normal_rows_,
)

ROW_ALIGNMENT = 64
MIN_OUTPUT_WIDTH = 2


class SplitPhi(NamedTuple):
    """Views of a tensor laid out like phi: per layer location and scale entries, and blocks."""

    locs: list[Params]
    scales: list[Params]
    loc_block: torch.Tensor
    scale_block: torch.Tensor


@dataclass
class _ParamsCache:
    """What ``QNetwork.cached_params`` keeps: views of phi and of its derived buffers."""

    raw: SplitPhi
    sigma: SplitPhi
    variance: SplitPhi | None
    params: tuple
    version: int = -1


class QNetwork(nn.Module):
    """Q_theta(s, .) for S seeds at once, with ``num_heads`` heads (K = 1 unless an ensemble).

    Maps observations of shape (S, B, obs_dim) to action values of shape (S, B, K, A). Every layer
    is built by ``layer`` (a class from ``ge_agents.posteriors``). An ensemble is a shared torso
    and K heads. With ``head_hidden_layer`` (Osband et al. 2016) each head owns the last hidden
    layer and an output layer: the torso is every hidden layer but the last, the heads' hidden
    layers are one layer K times as wide (they all read the torso's output) and their output
    layers one ``GroupedLinear`` (head k reads only its own hidden units). Without it, or with no
    hidden layer, each head is a linear layer on the torso of every hidden layer, the K of them
    side by side as one layer. With a ``prior_scale`` each weight has the prior N(0, c^2 /
    fan_in), c = ``prior_scale`` in the output layer and ``hidden_prior_scale`` (None: the same)
    in the others.
    """

    def __init__(
        self,
        layer: type[nn.Module],
        obs_dim: int,
        num_actions: int,
        hidden_sizes: Sequence[int],
        generators: Sequence[torch.Generator],
        rho: float | Sequence[float],
        num_heads: int = 1,
        prior_scale: float | None = None,
        head_hidden_layer: bool = False,
        hidden_prior_scale: float | None = None,
    ):
        super().__init__()
        self.num_heads, self.num_actions, S = num_heads, num_actions, len(generators)
        self.scale_transform = layer.scale_transform
        self.scale_transform_derivative = layer.scale_transform_derivative
        self.reads_variance = layer.reads_variance
        self.entropy_of, self.entropy_gradient_of = layer.entropy, layer.entropy_gradient
        self.fused_widths = layer is GaussianLinear  # a subclass may change softplus or H(q)
        """GE's widths: the KL term and the map to rho, over all of phi, in ``ge_agents.fused``."""
        self.num_outputs = num_heads * num_actions
        sizes = [obs_dim, *hidden_sizes, max(self.num_outputs, MIN_OUTPUT_WIDTH)]
        if num_heads > 1 and head_hidden_layer and hidden_sizes:
            if layer is not DiracLinear:
                raise ValueError("heads with their own hidden layer are Dirac layers")
            sizes[-2] *= num_heads  # the K heads' hidden layers side by side
            pairs = zip(sizes[:-2], sizes[1:-1], strict=True)
            layers = [layer(n_in, n_out, S) for n_in, n_out in pairs]
            layers.append(GroupedLinear(sizes[-2], sizes[-1], S, groups=num_heads))
        else:
            layers = [layer(n_in, n_out, S) for n_in, n_out in zip(sizes, sizes[1:], strict=False)]
        self.layers = nn.ModuleList(layers)
        self.locs = [
            (i, n, s) for i, m in enumerate(self.layers) for n, s in m.loc_shapes().items()
        ]
        self.scales = [
            (i, n, s) for i, m in enumerate(self.layers) for n, s in m.scale_shapes().items()
        ]
        self.loc_sizes = [math.prod(shape) for _, _, shape in self.locs]
        self.scale_sizes = [math.prod(shape) for _, _, shape in self.scales]
        used = sum(self.loc_sizes) + sum(self.scale_sizes)
        self.padding = -(-used // ROW_ALIGNMENT) * ROW_ALIGNMENT - used
        rhos = [rho] * S if isinstance(rho, int | float) else list(rho)  # initial rho, per seed
        self.phi = nn.Parameter(
            torch.stack([self._initial_row(g, r) for g, r in zip(generators, rhos, strict=True)])
        )
        self.prior_precision = (
            None if prior_scale is None else self._prior_precision(prior_scale, hidden_prior_scale)
        )
        self._cache: _ParamsCache | None = None
        self._draw_key = self._draw_buffer = self._draw_split = None

    def _prior_precision(
        self, prior_scale: float, hidden_prior_scale: float | None
    ) -> torch.Tensor:
        """1 / s^2 for each weight's prior N(0, s^2), s = c / sqrt(fan_in), shape (R,).

        c is ``prior_scale`` in the output layer and ``hidden_prior_scale`` (None: the same) in
        the others. The scale of a weight's prior follows PyTorch's init, whose std is
        1 / sqrt(3 fan_in): with c = 1 a layer's prior output scale does not depend on its width.
        """
        if [shape for _, _, shape in self.locs] != [shape for _, _, shape in self.scales]:
            raise ValueError("a Gaussian prior needs one scale per location (Gaussian layers)")
        hidden = prior_scale if hidden_prior_scale is None else hidden_prior_scale
        scales = [hidden] * (len(self.layers) - 1) + [prior_scale]  # c per layer
        return torch.cat(
            [
                torch.full((size,), self.layers[i].in_features / scales[i] ** 2)
                for (i, _, _), size in zip(self.scales, self.scale_sizes, strict=True)
            ]
        )

    def _initial_row(self, generator: torch.Generator, rho: float) -> torch.Tensor:
        """One seed's initial phi, drawn entry by entry from its generator, zero-padded."""
        values = [
            self.layers[i].initial(name, generator, rho).flatten()
            for i, name, _ in self.locs + self.scales
        ]
        return torch.cat([*values, torch.zeros(self.padding)])

    def split(self, flat: torch.Tensor, scale_map=None) -> SplitPhi:
        """Views of a tensor laid out like phi (S, P), its scale block mapped by ``scale_map``."""
        S = flat.shape[0]
        loc, scale, _ = flat.split(
            [sum(self.loc_sizes), sum(self.scale_sizes), self.padding], dim=1
        )
        scale = scale if scale_map is None else scale_map(scale)
        locs: list[Params] = [{} for _ in self.layers]
        scales: list[Params] = [{} for _ in self.layers]
        for views, entries, block, sizes in (
            (locs, self.locs, loc, self.loc_sizes),
            (scales, self.scales, scale, self.scale_sizes),
        ):
            for (i, name, shape), chunk in zip(entries, block.split(sizes, dim=1), strict=True):
                views[i][name] = chunk.view(S, *shape)
        return SplitPhi(locs, scales, loc, scale)

    def params(self) -> tuple[list[Params], list[Params], torch.Tensor, torch.Tensor]:
        """Views of phi: per layer locations and (transformed) scales; all scales, all locations.

        Returns ``(locs, scales, scale_block, loc_block)``; the blocks have shapes (S, R), (S, L).
        """
        views = self.split(self.phi, self.scale_transform)
        return views.locs, views.scales, views.scale_block, views.loc_block

    def cached_params(self) -> tuple:
        """``params()`` without autograd, from buffers refreshed only when phi has changed.

        The views are made once; the sigmas, and the variances sigma^2 of layers that read
        them (``reads_variance``), are recomputed in place when phi's version counter moves
        (an optimizer step, ``load_state_dict``, an in-place edit of a view all bump it).
        No ``no_grad`` is needed (and none is paid for on every call): every view and buffer
        is of ``phi.detach()`` or made apart from phi.
        """
        cache, phi = self._cache, self.phi
        if cache is None or cache.raw.loc_block.data_ptr() != phi.data_ptr():
            cache = self._cache = self._new_cache()
        if cache.version != phi._version:
            if self.scale_transform is not None:
                variance = None if cache.variance is None else cache.variance.scale_block
                raw, sigma = cache.raw.scale_block, cache.sigma.scale_block
                self.scale_transform(raw, out=sigma, square=variance)
            cache.version = phi._version
        return cache.params

    def _new_cache(self) -> _ParamsCache:
        """Views of phi and of phi-shaped buffers for its sigmas and variances (same strides).

        The views are of ``phi.detach()``, so they may be read under autograd too (an actor's
        gradient through a critic), where views of phi made without autograd may not.
        """
        raw = self.split(self.phi.detach())
        if self.scale_transform is None:
            return _ParamsCache(
                raw, raw, None, (raw.locs, raw.scales, raw.scale_block, raw.loc_block)
            )
        sigma = self.split(torch.empty_like(self.phi))
        variance = self.split(torch.empty_like(self.phi)) if self.reads_variance else None
        scales = [dict(layer) for layer in sigma.scales]
        for layer, variances in zip(scales, variance.scales if variance else [], strict=False):
            layer.update({name.replace("sigma", "variance"): v for name, v in variances.items()})
        return _ParamsCache(
            raw, sigma, variance, (raw.locs, scales, sigma.scale_block, raw.loc_block)
        )

    def noise_size(self, batch: int) -> int:
        """Per-seed count of the normals a ``SAMPLE`` pass over ``batch`` inputs needs."""
        return sum(math.prod(layer.noise_shape(batch)) for layer in self.layers)

    def split_noise(self, flat: torch.Tensor, batch: int) -> list[torch.Tensor | None]:
        """Per-layer views of standard normals ``flat`` (S, ``noise_size(batch)``)."""
        shapes = [layer.noise_shape(batch) for layer in self.layers]
        sizes = [math.prod(shape) for shape in shapes]
        if sum(sizes) == 0:
            return [None] * len(self.layers)
        S = flat.shape[0]
        return [
            chunk.view(S, *shape)
            for chunk, shape in zip(flat.split(sizes, dim=1), shapes, strict=True)
        ]

    def _draw(self, noise: Noise, batch: int, generators) -> list[torch.Tensor | None]:
        """Fresh normals for every layer of a ``SAMPLE`` pass, one draw per seed.

        They go into a buffer kept for the next pass of the same shape (acting draws one every
        step); the pass's outputs never alias it.
        """
        size = self.noise_size(batch)
        if noise is not Noise.SAMPLE or size == 0:
            return [None] * len(self.layers)
        key = (batch, self.phi.dtype)
        if self._draw_key != key:
            self._draw_buffer = self.phi.new_empty(self.phi.shape[0], size)
            self._draw_split, self._draw_key = self.split_noise(self._draw_buffer, batch), key
        normal_rows_(self._draw_buffer, generators)
        return self._draw_split

    def q(self, params, obs: torch.Tensor, noise: Noise, generators, eps=None) -> torch.Tensor:
        """Action values (S, B, K, A) of ``obs`` under ``noise``, from given ``params()``.

        A ``SAMPLE`` pass uses the per-layer normals ``eps`` if given, else draws them.
        """
        locs, scales = params[:2]
        if eps is None:
            eps = self._draw(noise, obs.shape[1], generators)
        x, last = obs, len(self.layers) - 1
        for i, layer in enumerate(self.layers):
            x = layer.forward(locs[i], scales[i], x, noise, eps[i])  # no module hooks here
            if i < last:
                x = torch.relu(x)
        return self._outputs(x)

    def hidden_outputs(self, obs: torch.Tensor) -> list[torch.Tensor]:
        """Each hidden layer's ReLU outputs (S, B, width) for ``obs`` under the mean theta."""
        locs, scales = self.cached_params()[:2]
        x, outputs = obs, []
        for i, layer in enumerate(self.layers[:-1]):
            x = torch.relu(layer.forward(locs[i], scales[i], x, Noise.MEAN, None))
            outputs.append(x)
        return outputs

    def _outputs(self, x: torch.Tensor) -> torch.Tensor:
        """The last layer's (S, B, width) as (S, B, K, A), less the unread column if any."""
        return x[..., : self.num_outputs].unflatten(-1, (self.num_heads, self.num_actions))

    def forward(self, obs: torch.Tensor, noise: Noise, generators) -> torch.Tensor:
        """Return action values of shape (S, B, K, A) under ``noise``."""
        return self.q(self.params(), obs, noise, generators)

    def neg_kl(self, params) -> torch.Tensor:
        """-KL(q_phi || p) per seed (S,), up to a constant: H(q) + E_q[log p(theta)].

        With the flat prior (no ``prior_scale``) this is the entropy H(q) alone, as in eq. (7);
        with the Gaussian prior, E_q[log N(theta; 0, s^2)] = -sum (mu^2 + sigma^2) / (2 s^2)
        + const pulls every width towards its prior s, so the objective has a finite optimum.
        """
        scale, loc = params[2], params[3]
        if self.fused_widths:  # log sigma and the prior's summands in one pass
            log_scale, moments = fused.neg_kl_terms(scale, loc, self.prior_precision)
            entropy = GaussianLinear.entropy_of_logs(log_scale)
        else:
            entropy, moments = self.entropy_of(scale), None
            if self.prior_precision is not None:
                moments = (loc.square() + scale.square()) * self.prior_precision
        return entropy if moments is None else entropy - 0.5 * moments.sum(dim=1)

    def add_neg_kl_gradient(self, params, weight: torch.Tensor, grad: SplitPhi) -> None:
        """Add ``weight`` (one per seed, (S,) or (1,)) times d neg_kl / d(mu, sigma) to grad.

        dH/d sigma = 1 / sigma (Gaussian layers); the prior adds -mu / s^2 and -sigma / s^2.
        """
        scale, loc = params[2], params[3]
        weight = weight.view(-1, 1)
        grad.scale_block.addcmul_(self.entropy_gradient_of(scale), weight)
        if self.prior_precision is not None:
            grad.loc_block.addcmul_(loc * self.prior_precision, weight, value=-1.0)
            grad.scale_block.addcmul_(scale * self.prior_precision, weight, value=-1.0)

    # ---- the hand-derived gradient step ---------------------------------------------------------

    def sample_forward(self, obs: torch.Tensor, eps) -> tuple[torch.Tensor, list]:
        """A ``SAMPLE`` pass with the normals ``eps``: (action values (S, B, K, A), tape).

        It reads ``cached_params()``; the tape holds what ``sample_backward`` needs: each
        layer's saved tensors and output.
        """
        locs, scales = self.cached_params()[:2]
        x, tape, last = obs, [], len(self.layers) - 1
        for i, layer in enumerate(self.layers):
            out, saved = layer.sample_forward(locs[i], scales[i], x, eps[i])
            x = out.relu_() if i < last else out  # the backward needs the ReLU's output only
            tape.append((saved, x))
        return self._outputs(x), tape

    def sample_backward(self, tape: list, dq: torch.Tensor, d_neg_kl, grad: SplitPhi):
        """Write into ``grad`` the gradient in phi of L = sum(dq Q) + d_neg_kl sum(neg_kl).

        Q and ``tape`` came from ``sample_forward``, ``dq`` (S, B, K, A) is dL/dQ, and ``grad``
        is the ``split`` of an (S, P) tensor, whose padding stays as it is.
        """
        params = self.cached_params()
        locs, scales = params[:2]
        dout, layers = self._padded(dq.flatten(-2)), self.layers
        for i in reversed(range(len(layers))):
            saved, _ = tape[i]
            layer_grads = (grad.locs[i], grad.scales[i])
            dx = layers[i].sample_backward(
                locs[i], scales[i], saved, dout, layer_grads, input_grad=i > 0
            )
            if i > 0:  # through the ReLU, as its autograd backward does: 0 where it output 0
                dout = torch.ops.aten.threshold_backward(dx, tape[i - 1][1], 0.0)
        if self.fused_widths:  # the KL term's gradient and d sigma / d rho in one pass
            scale, loc, rho = params[2], params[3], self._cache.raw.scale_block
            fused.kl_gradient(
                grad.loc_block, grad.scale_block, scale, loc, rho, self.prior_precision, d_neg_kl
            )
            return
        if d_neg_kl is not None:  # (S,) or (1,): the KL term's weight per seed
            self.add_neg_kl_gradient(params, d_neg_kl, grad)
        if self.scale_transform_derivative is not None:  # d sigma / d rho
            grad.scale_block.mul_(self.scale_transform_derivative(self._cache.raw.scale_block))

    @torch.no_grad()
    def held_input_gradient(
        self, x: torch.Tensor, dq: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Q (S, B, K, A) of inputs x under the held theta, and d sum(dq Q) / dx (S, B, in).

        The gradient an actor needs through a sampled critic: the held theta is one plain
        network (``held_weights``), so the pass is x W + b per layer and the way back dout W^T.
        """
        locs, scales = self.cached_params()[:2]
        weights = [layer.held_weights(locs[i], scales[i]) for i, layer in enumerate(self.layers)]
        outputs, last = [], len(weights) - 1
        for i, (weight, bias) in enumerate(weights):
            x = torch.baddbmm(bias, x, weight)
            outputs.append(x.relu_() if i < last else x)
        dout = self._padded(dq.flatten(-2))
        for i in reversed(range(len(weights))):
            dx = torch.bmm(dout, weights[i][0].transpose(1, 2))
            if i > 0:
                dout = torch.ops.aten.threshold_backward(dx, outputs[i - 1], 0.0)
        return self._outputs(x), dx

    def _padded(self, dout: torch.Tensor) -> torch.Tensor:
        """dL/d(last layer's outputs), zero for the spare output nothing reads."""
        spare = self.layers[-1].out_features - dout.shape[-1]
        return torch.nn.functional.pad(dout, (0, spare)) if spare else dout

    def resample(self, seeds: torch.Tensor, generators) -> None:
        """Draw every layer's new held noise for the seeds whose index is in ``seeds``."""
        for layer in self.layers:
            layer.resample(seeds, generators)
