"""Parameter distributions q_phi(theta), as batched linear layers with a leading seed axis.

A layer maps inputs of shape (S, B, in) to (S, B, out), where S is the number of seeds trained in
lockstep. It owns no parameters: it declares its part of phi, location entries (``loc_shapes``)
and scale entries (``scale_shapes``, stored raw and mapped by ``scale_transform``), and reads
views of the network's flat phi (``ge_agents.networks``). A forward pass uses one of three
thetas (``Noise``):

- ``MEAN``: theta = the mean of q (greedy evaluation, ``explore=False``).
- ``SAMPLE``: a fresh theta ~ q, from standard normals ``eps`` of shape ``noise_shape(B)``
  that the network draws for all layers at once. GE's Gaussian (``GaussianLinear``) draws one
  theta per minibatch element through the local reparameterization trick (Kingma et al. 2015):
  given the input x, each output is Gaussian with mean x mu and variance x^2 sigma^2, so
  sampling the outputs samples theta exactly and costs out, not in x out, normals. NoisyNet's
  layers (``IndependentLinear``, ``FactorizedLinear``) draw one theta per seed per pass, for the
  whole minibatch, as Fortunato et al. (2018) do.
- ``HELD``: theta = mu + sigma eps with the noise eps last drawn by ``resample`` (acting with
  the noise held for an episode, or for k steps; theta still moves with mu and sigma).

The three Gaussian layers differ as the papers define them:

=====================  ==================  ======================  ===========================
layer                  phi stores          initial mu, sigma       theta drawn
=====================  ==================  ======================  ===========================
``GaussianLinear``     mu, rho; sigma =    U(+-1/sqrt(p)),         per minibatch element
(GE)                   softplus(rho)       softplus(rho)           (local reparameterization)
``IndependentLinear``  mu, sigma           U(+-sqrt(3/p)),         per pass
(NoisyNet)                                 softplus(rho) = 0.017
``FactorizedLinear``   mu, sigma           U(+-1/sqrt(p)),         per pass, factorized
(NoisyNet)                                 0.5 / sqrt(p)
=====================  ==================  ======================  ===========================

(p: the layer's fan-in.) Adam moves a learned sigma by about the step size per update, and
sigma = softplus(rho) by about sigmoid(rho) times that (0.017 times at sigma = 0.017).
``GroupedLinear`` is a Dirac layer of K blocks side by side, block k reading only its own
inputs: the output layers of Bootstrapped DQN's heads.

Training does not go through autograd: ``sample_forward`` is the ``SAMPLE`` pass keeping what
its gradient needs, and ``sample_backward`` is that gradient derived by hand, a few batched
products per layer (``tests/ge_agents/test_gradients.py`` checks it against autograd). It writes
dL/d(loc) and dL/d(scale) (the scale as the layer reads it, sigma; the network applies the
derivative of ``scale_transform``) into views of the gradient of phi, and returns dL/dx.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Sequence

import torch
from torch import nn
from torch.nn import functional as F

from ge_agents import fused
from ge_agents.fused import SOFTPLUS_THRESHOLD

FACTORIZED_SIGMA0 = 0.5  # Fortunato et al. (2018), Section 3.1
LOG_2PI_E = math.log(2 * math.pi * math.e)
Params = dict[str, torch.Tensor]
Shapes = dict[str, tuple[int, ...]]


class Noise(enum.Enum):
    """Which theta a forward pass uses."""

    MEAN = "mean"
    SAMPLE = "sample"
    HELD = "held"


def softplus(
    rho: torch.Tensor, out: torch.Tensor | None = None, square: torch.Tensor | None = None
) -> torch.Tensor:
    """Return sigma = log(1 + exp(rho)), and rho itself above 20, as ``F.softplus`` does.

    Without ``out`` it is ``F.softplus`` (autograd). With ``out`` (no autograd) it writes
    max(log1p(exp(min(rho, 20))), rho) there, the same function (softplus(rho) > rho), in
    about half the time of ``F.softplus`` here (the two may differ in the last bit), and sigma^2
    into ``square`` if given: one pass of ``ge_agents.fused`` where it runs.
    """
    if out is None:
        if square is not None:
            raise ValueError("softplus: square= needs out= (the squares are of out's sigmas)")
        return F.softplus(rho)
    fused.softplus(rho, out, square)
    return out


def normal_rows_(out: torch.Tensor, generators: Sequence[torch.Generator]) -> torch.Tensor:
    """Fill ``out`` (S, ...) with standard normals in place, row s from ``generators[s]``.

    Row s gets the numbers ``torch.randn(out.shape[1:], generator=generators[s])`` would give.
    """
    for row, generator in zip(out, generators, strict=True):
        row.normal_(generator=generator)
    return out


def _uniform(
    shape: tuple[int, ...], fan_in: int, generator: torch.Generator, gain: float = 1.0
) -> torch.Tensor:
    """U(-gain/sqrt(fan_in), gain/sqrt(fan_in)): PyTorch's default Linear init at gain 1."""
    bound = gain / math.sqrt(fan_in)
    return torch.empty(shape).uniform_(-bound, bound, generator=generator)


def softplus_value(rho: float) -> float:
    """softplus(rho) = log(1 + exp(rho)) of a Python float, in float64 (rho itself above 20)."""
    return rho if rho > SOFTPLUS_THRESHOLD else math.log1p(math.exp(rho))


NARROW_OUTPUT = 4
"""Widths up to which a weight gradient x^T dout is computed as (dout^T x)^T (``outer_sums``)."""


def outer_sums(
    x: torch.Tensor, dout: torch.Tensor, out: torch.Tensor | None = None
) -> torch.Tensor:
    """x^T dout (S, in, out) for x (S, B, in) and dout (S, B, out), into ``out`` if given.

    Without ``out`` a narrow one is returned as a transposed view.

    The BLAS here takes 2-4x longer on (in, B) x (B, out) than on (out, B) x (B, in) when out
    is a few actions and in a hidden layer, as in every output layer (``bench/products.py``),
    so such a gradient is (dout^T x)^T. Each entry is a sum over B either way; on the default
    shapes (100 hidden units, batch 64, 2 or 3 actions) the bits are the same, on some others
    the BLAS sums in another order (float32 rounding).
    """
    if dout.shape[-1] <= NARROW_OUTPUT < x.shape[-1]:
        sums = torch.bmm(dout.transpose(1, 2), x).transpose(1, 2)
        return sums if out is None else out.copy_(sums)
    return torch.bmm(x.transpose(1, 2), dout, out=out)


def _linear_backward(
    x: torch.Tensor, dout: torch.Tensor, grad_weight: torch.Tensor, grad_bias: torch.Tensor
) -> None:
    """Write the gradients of x W + b, x^T dout and sum_B dout, into the given views."""
    outer_sums(x, dout, out=grad_weight)
    torch.sum(dout, dim=1, keepdim=True, out=grad_bias)


class DiracLinear(nn.Module):
    """q(theta) = delta(theta - phi): a plain linear layer (DQN, Bootstrapped DQN)."""

    scale_transform: Callable[..., torch.Tensor] | None = None
    """Maps stored scale entries to the stds the layer reads (``out=`` optional; with ``out``,
    ``square=`` also gets the stds' squares); None: as is."""
    scale_transform_derivative: Callable[[torch.Tensor], torch.Tensor] | None = None
    reads_variance = False
    """Whether a ``SAMPLE`` pass reads sigma^2: the network's cache then supplies it."""

    def __init__(self, in_features: int, out_features: int, num_seeds: int):
        super().__init__()
        self.in_features, self.out_features = in_features, out_features

    def loc_shapes(self) -> Shapes:
        """Per-seed shapes of this layer's location entries of phi."""
        return {"weight": (self.in_features, self.out_features), "bias": (1, self.out_features)}

    def scale_shapes(self) -> Shapes:
        """Per-seed shapes of this layer's scale entries of phi (none for a Dirac)."""
        return {}

    def initial(self, name: str, generator: torch.Generator, rho: float) -> torch.Tensor:
        """PyTorch's default initial value of one seed's location entry ``name``."""
        return _uniform(self.loc_shapes()[name], self.in_features, generator)

    def noise_shape(self, batch: int) -> tuple[int, ...]:
        """Per-seed shape of the normals a ``SAMPLE`` pass needs (none for a Dirac)."""
        return (0,)

    def forward(
        self, loc: Params, scale: Params, x: torch.Tensor, noise: Noise, eps
    ) -> torch.Tensor:
        """Return x W + b for inputs of shape (S, B, in)."""
        return torch.baddbmm(loc["bias"], x, loc["weight"])

    def sample_forward(self, loc: Params, scale: Params, x: torch.Tensor, eps) -> tuple:
        """The ``SAMPLE`` pass and what ``sample_backward`` needs: (out, saved)."""
        return self.forward(loc, scale, x, Noise.SAMPLE, eps), (x,)

    def sample_backward(
        self,
        loc: Params,
        scale: Params,
        saved: tuple,
        dout: torch.Tensor,
        grads: tuple[Params, Params],
        input_grad: bool = True,
    ) -> torch.Tensor | None:
        """Write dL/dW = x^T dout and dL/db = sum_B dout into ``grads`` = (loc, scale) views.

        Returns dL/dx = dout W^T (None unless ``input_grad``).
        """
        (x,) = saved
        grad_loc, _ = grads
        _linear_backward(x, dout, grad_loc["weight"], grad_loc["bias"])
        return torch.bmm(dout, loc["weight"].transpose(1, 2)) if input_grad else None

    def held_weights(self, loc: Params, scale: Params) -> tuple[torch.Tensor, torch.Tensor]:
        """The held theta as (W, b): the ``HELD`` pass is x W + b."""
        return loc["weight"], loc["bias"]

    def resample(self, seeds: torch.Tensor, generators) -> None:
        """Nothing to draw: theta = phi."""

    @staticmethod
    def entropy(scales: torch.Tensor) -> torch.Tensor:
        """Zero per seed: no entropy term in the loss (shape (S,))."""
        return scales.new_zeros(scales.shape[0])

    @staticmethod
    def entropy_gradient(scales: torch.Tensor) -> torch.Tensor:
        """dH/d(scales): zero, shape (S, R)."""
        return torch.zeros_like(scales)


class GaussianLinear(DiracLinear):
    """GE's independent Gaussian per weight, N(mu, softplus(rho)^2), theta drawn per element.

    Also NoisyNet's with ``noise="ge"``: the parameterization the paper's unification assumes.
    """

    scale_transform = staticmethod(softplus)
    scale_transform_derivative = staticmethod(torch.sigmoid)  # d softplus(rho) / d rho
    reads_variance = True

    def __init__(self, in_features: int, out_features: int, num_seeds: int):
        super().__init__(in_features, out_features, num_seeds)
        self.register_buffer("weight_eps", torch.zeros(num_seeds, in_features, out_features))
        self.register_buffer("bias_eps", torch.zeros(num_seeds, 1, out_features))

    def loc_shapes(self) -> Shapes:
        """A mean for each weight and bias."""
        return {
            "weight_mu": (self.in_features, self.out_features),
            "bias_mu": (1, self.out_features),
        }

    def scale_shapes(self) -> Shapes:
        """A rho for each weight and bias; the layer reads sigma = softplus(rho)."""
        return {
            "weight_sigma": (self.in_features, self.out_features),
            "bias_sigma": (1, self.out_features),
        }

    def initial(self, name: str, generator: torch.Generator, rho: float) -> torch.Tensor:
        """Means as PyTorch's default init; every rho at the seed's ``rho``."""
        if name.endswith("_sigma"):
            return torch.full(self.scale_shapes()[name], float(rho))
        return _uniform(self.loc_shapes()[name], self.in_features, generator)

    def noise_shape(self, batch: int) -> tuple[int, ...]:
        """One normal per output per minibatch element (local reparameterization)."""
        return (batch, self.out_features)

    def forward(
        self, loc: Params, scale: Params, x: torch.Tensor, noise: Noise, eps
    ) -> torch.Tensor:
        """Return the layer's outputs under ``noise`` for inputs of shape (S, B, in)."""
        mean = torch.baddbmm(loc["bias_mu"], x, loc["weight_mu"])
        if noise is Noise.MEAN:
            return mean
        weight_sigma, bias_sigma = scale["weight_sigma"], scale["bias_sigma"]
        if noise is Noise.HELD:
            return mean + torch.baddbmm(
                bias_sigma * self.bias_eps, x, weight_sigma * self.weight_eps
            )
        return self._sample(mean, scale, x, eps)[0]

    @staticmethod
    def _sample(mean: torch.Tensor, scale: Params, x: torch.Tensor, eps: torch.Tensor) -> tuple:
        """Local reparameterization: mean + sqrt(x^2 sigma_W^2 + sigma_b^2) * eps, and parts.

        The variances sigma^2 come from ``scale`` when the network's cache put them there.
        """
        if "weight_variance" in scale:
            weight_variance, bias_variance = scale["weight_variance"], scale["bias_variance"]
        else:
            weight_variance, bias_variance = (
                scale["weight_sigma"].square(),
                scale["bias_sigma"].square(),
            )
        x_squared = x.square()
        std = torch.baddbmm(bias_variance, x_squared, weight_variance)
        out = fused.sample_outputs(mean, std, eps)  # std becomes sqrt(v)
        return out, (x, x_squared, weight_variance, std, eps)

    def sample_forward(self, loc: Params, scale: Params, x: torch.Tensor, eps) -> tuple:
        """The ``SAMPLE`` pass and what ``sample_backward`` needs: (out, saved)."""
        return self._sample(torch.baddbmm(loc["bias_mu"], x, loc["weight_mu"]), scale, x, eps)

    def sample_backward(
        self,
        loc: Params,
        scale: Params,
        saved: tuple,
        dout: torch.Tensor,
        grads: tuple[Params, Params],
        input_grad: bool = True,
    ) -> torch.Tensor | None:
        """Gradients of out = x mu + b_mu + sqrt(v) eps, v = x^2 sigma_W^2 + sigma_b^2.

        With u = dout eps / sqrt(v) = 2 dL/dv: dL/d mu_W = x^T dout, dL/d b_mu = sum_B dout,
        dL/d sigma_W = 2 sigma_W dL/d(sigma_W^2) = sigma_W (x^2)^T u, dL/d sigma_b =
        sigma_b sum_B u, and dL/dx = dout mu_W^T + 2 x (dL/dv sigma_W^2^T) = dout mu_W^T
        + x (u sigma_W^2^T). Writes the first four into ``grads`` = (loc, scale) views and
        returns the last (None unless ``input_grad``).
        """
        x, x_squared, weight_variance, std, eps = saved
        grad_loc, grad_scale = grads
        u = torch.mul(dout, eps).div_(std)
        _linear_backward(x, dout, grad_loc["weight_mu"], grad_loc["bias_mu"])
        weight_sigma, bias_sigma = scale["weight_sigma"], scale["bias_sigma"]
        torch.mul(outer_sums(x_squared, u), weight_sigma, out=grad_scale["weight_sigma"])
        torch.mul(u.sum(dim=1, keepdim=True), bias_sigma, out=grad_scale["bias_sigma"])
        if not input_grad:
            return None
        dx = torch.bmm(u, weight_variance.transpose(1, 2)).mul_(x)
        return torch.baddbmm(dx, dout, loc["weight_mu"].transpose(1, 2))

    def held_weights(self, loc: Params, scale: Params) -> tuple[torch.Tensor, torch.Tensor]:
        """The held theta as (W, b) = (mu_W + sigma_W eps_W, mu_b + sigma_b eps_b)."""
        return (
            torch.addcmul(loc["weight_mu"], scale["weight_sigma"], self.weight_eps),
            torch.addcmul(loc["bias_mu"], scale["bias_sigma"], self.bias_eps),
        )

    @torch.no_grad()
    def resample(self, seeds: torch.Tensor, generators) -> None:
        """Draw new held noise for the seeds whose index is in ``seeds``."""
        for s in seeds.tolist():
            self.weight_eps[s].normal_(generator=generators[s])
            self.bias_eps[s].normal_(generator=generators[s])

    @staticmethod
    def entropy(scales: torch.Tensor) -> torch.Tensor:
        """H(q) per seed from all its sigmas (S, R): sum of log(sigma) + R log(2 pi e) / 2."""
        return GaussianLinear.entropy_of_logs(scales.log())

    @staticmethod
    def entropy_of_logs(log_scales: torch.Tensor) -> torch.Tensor:
        """H(q) per seed from the logs of all its sigmas (S, R)."""
        return log_scales.sum(dim=1) + 0.5 * LOG_2PI_E * log_scales.shape[1]

    @staticmethod
    def entropy_gradient(scales: torch.Tensor) -> torch.Tensor:
        """dH/d sigma = 1 / sigma, shape (S, R)."""
        return scales.reciprocal()


class IndependentLinear(DiracLinear):
    """Fortunato et al.'s independent Gaussian noise: theta = mu + sigma * eps, one per pass.

    One eps per weight and bias, drawn once per seed per forward pass, shared by the whole
    minibatch (Fortunato et al. 2018, Section 3). The stds are learned directly (no softplus);
    means start at U(-sqrt(3/p), sqrt(3/p)) and stds at softplus(rho), 0.017 at the default
    ``rho`` (Section 3.2; p: the fan-in).
    """

    def __init__(self, in_features: int, out_features: int, num_seeds: int):
        super().__init__(in_features, out_features, num_seeds)
        self.register_buffer("held_eps", torch.zeros(num_seeds, *self.noise_shape(1)))

    loc_shapes = GaussianLinear.loc_shapes
    scale_shapes = GaussianLinear.scale_shapes

    def initial(self, name: str, generator: torch.Generator, rho: float) -> torch.Tensor:
        """Means U(+-sqrt(3/p)); every std at softplus(rho), computed in float64."""
        if name.endswith("_sigma"):
            return torch.full(self.scale_shapes()[name], softplus_value(float(rho)))
        return _uniform(self.loc_shapes()[name], self.in_features, generator, math.sqrt(3.0))

    def noise_shape(self, batch: int) -> tuple[int, ...]:
        """One normal per weight (rows 0..in-1) and per bias (the last row), whatever the batch."""
        return (self.in_features + 1, self.out_features)

    def forward(
        self, loc: Params, scale: Params, x: torch.Tensor, noise: Noise, eps
    ) -> torch.Tensor:
        """Return x W + b, theta = (W, b) the mean, the held draw or the draw ``eps``."""
        if noise is Noise.MEAN:
            return torch.baddbmm(loc["bias_mu"], x, loc["weight_mu"])
        return self.sample_forward(loc, scale, x, self.held_eps if noise is Noise.HELD else eps)[0]

    def _theta(self, loc: Params, scale: Params, eps: torch.Tensor) -> tuple:
        """(W, b) = (mu_W + sigma_W eps_W, mu_b + sigma_b eps_b), and eps as (eps_W, eps_b)."""
        eps_weight, eps_bias = eps[:, : self.in_features], eps[:, self.in_features :]
        weight = torch.addcmul(loc["weight_mu"], scale["weight_sigma"], eps_weight)
        bias = torch.addcmul(loc["bias_mu"], scale["bias_sigma"], eps_bias)
        return weight, bias, eps_weight, eps_bias

    def sample_forward(self, loc: Params, scale: Params, x: torch.Tensor, eps) -> tuple:
        """The ``SAMPLE`` pass x W + b and what ``sample_backward`` needs: (out, saved)."""
        weight, bias, eps_weight, eps_bias = self._theta(loc, scale, eps)
        return torch.baddbmm(bias, x, weight), (x, weight, eps_weight, eps_bias)

    def sample_backward(
        self,
        loc: Params,
        scale: Params,
        saved: tuple,
        dout: torch.Tensor,
        grads: tuple[Params, Params],
        input_grad: bool = True,
    ) -> torch.Tensor | None:
        """Gradients of out = x (mu_W + sigma_W eps_W) + mu_b + sigma_b eps_b.

        dL/d mu_W = dL/dW = x^T dout, dL/d sigma_W = dL/dW * eps_W, dL/d mu_b = sum_B dout,
        dL/d sigma_b = dL/d mu_b * eps_b, written into ``grads`` = (loc, scale) views; returns
        dL/dx = dout W^T (None unless ``input_grad``).
        """
        x, weight, eps_weight, eps_bias = saved
        grad_loc, grad_scale = grads
        _linear_backward(x, dout, grad_loc["weight_mu"], grad_loc["bias_mu"])
        torch.mul(grad_loc["weight_mu"], eps_weight, out=grad_scale["weight_sigma"])
        torch.mul(grad_loc["bias_mu"], eps_bias, out=grad_scale["bias_sigma"])
        return torch.bmm(dout, weight.transpose(1, 2)) if input_grad else None

    def held_weights(self, loc: Params, scale: Params) -> tuple[torch.Tensor, torch.Tensor]:
        """The held theta as (W, b)."""
        return self._theta(loc, scale, self.held_eps)[:2]

    @torch.no_grad()
    def resample(self, seeds: torch.Tensor, generators) -> None:
        """Draw new held noise for the seeds whose index is in ``seeds``."""
        _redraw(self.held_eps, seeds, generators)


def _redraw(held_eps: torch.Tensor, seeds: torch.Tensor, generators) -> None:
    """Redraw the held normals of the seeds whose index is in ``seeds``, each from its stream."""
    for s in seeds.tolist():
        held_eps[s].normal_(generator=generators[s])


def _signed_sqrt(x: torch.Tensor) -> torch.Tensor:
    """Fortunato's f(x) = sgn(x) sqrt(|x|)."""
    return x.sign() * x.abs().sqrt()


class FactorizedLinear(DiracLinear):
    """Fortunato et al.'s factorized Gaussian noise: eps_ij = f(eps_i) f(eps_j) (NoisyNet).

    The stds are learned directly (no softplus) and start at sigma_0 / sqrt(in), sigma_0 = 0.5,
    as in the NoisyNet paper; ``rho`` is not used.
    """

    def __init__(self, in_features: int, out_features: int, num_seeds: int):
        super().__init__(in_features, out_features, num_seeds)
        self.register_buffer("held_eps", torch.zeros(num_seeds, 1, in_features + out_features))

    loc_shapes = GaussianLinear.loc_shapes
    scale_shapes = GaussianLinear.scale_shapes

    def initial(self, name: str, generator: torch.Generator, rho: float) -> torch.Tensor:
        """Means as PyTorch's default init; stds sigma_0 / sqrt(in) (``rho`` is not used)."""
        if name.endswith("_sigma"):
            value = FACTORIZED_SIGMA0 / math.sqrt(self.in_features)
            return torch.full(self.scale_shapes()[name], value)
        return _uniform(self.loc_shapes()[name], self.in_features, generator)

    def noise_shape(self, batch: int) -> tuple[int, ...]:
        """One noise vector per seed for the whole minibatch: eps_in and eps_out side by side."""
        return (1, self.in_features + self.out_features)

    def forward(
        self, loc: Params, scale: Params, x: torch.Tensor, noise: Noise, eps
    ) -> torch.Tensor:
        """Return x (mu + sigma * f_in f_out^T) + b, computed without forming the noise matrix."""
        mean = torch.baddbmm(loc["bias_mu"], x, loc["weight_mu"])
        if noise is Noise.MEAN:
            return mean
        return self._sample(mean, scale, x, self.held_eps if noise is Noise.HELD else eps)[0]

    def _sample(self, mean: torch.Tensor, scale: Params, x: torch.Tensor, eps) -> tuple:
        """Return mean + ((x f_in) sigma_W + sigma_b) f_out and the parts its gradient needs."""
        f = _signed_sqrt(eps)
        f_in, f_out = f[..., : self.in_features], f[..., self.in_features :]
        x_in = x * f_in
        noise = torch.baddbmm(scale["bias_sigma"], x_in, scale["weight_sigma"])
        return torch.addcmul(mean, noise, f_out), (x, x_in, f_in, f_out)

    sample_forward = GaussianLinear.sample_forward  # the mean as GE's, then its own noise

    def sample_backward(
        self,
        loc: Params,
        scale: Params,
        saved: tuple,
        dout: torch.Tensor,
        grads: tuple[Params, Params],
        input_grad: bool = True,
    ) -> torch.Tensor | None:
        """Gradients of out = x mu_W + b_mu + ((x f_in) sigma_W + sigma_b) f_out.

        With g = dout f_out: dL/d sigma_W = (x f_in)^T g, dL/d sigma_b = sum_B g and
        dL/dx = dout mu_W^T + (g sigma_W^T) f_in (None unless ``input_grad``); the means'
        gradients are a Dirac layer's. Writes all but dL/dx into ``grads`` = (loc, scale) views.
        """
        x, x_in, f_in, f_out = saved
        grad_loc, grad_scale = grads
        g = dout * f_out
        _linear_backward(x, dout, grad_loc["weight_mu"], grad_loc["bias_mu"])
        _linear_backward(x_in, g, grad_scale["weight_sigma"], grad_scale["bias_sigma"])
        if not input_grad:
            return None
        dx = torch.bmm(g, scale["weight_sigma"].transpose(1, 2)).mul_(f_in)
        return torch.baddbmm(dx, dout, loc["weight_mu"].transpose(1, 2))

    def held_weights(self, loc: Params, scale: Params) -> tuple[torch.Tensor, torch.Tensor]:
        """The held theta as (W, b) = (mu_W + sigma_W f_in^T f_out, mu_b + sigma_b f_out)."""
        f = _signed_sqrt(self.held_eps)
        f_in, f_out = f[..., : self.in_features], f[..., self.in_features :]
        noise = torch.bmm(f_in.transpose(1, 2), f_out)
        return (
            torch.addcmul(loc["weight_mu"], scale["weight_sigma"], noise),
            torch.addcmul(loc["bias_mu"], scale["bias_sigma"], f_out),
        )

    @torch.no_grad()
    def resample(self, seeds: torch.Tensor, generators) -> None:
        """Draw new held noise for the seeds whose index is in ``seeds``."""
        _redraw(self.held_eps, seeds, generators)


class GroupedLinear(DiracLinear):
    """K Dirac linear layers side by side, block k of the outputs reading block k of the inputs.

    Bootstrapped DQN's heads end in it: the heads' own hidden layers are one wide layer (they
    all read the torso), and their output layers this one, so no head reads another's units.
    Inputs (S, B, K in_k) map to (S, B, K out_k); each block starts as PyTorch's default init
    for its own fan-in in_k.
    """

    def __init__(self, in_features: int, out_features: int, num_seeds: int, groups: int):
        if in_features % groups or out_features % groups:
            raise ValueError(f"{groups} groups must divide {in_features} and {out_features}")
        super().__init__(in_features, out_features, num_seeds)
        self.groups = groups
        self.group_in, self.group_out = in_features // groups, out_features // groups

    def loc_shapes(self) -> Shapes:
        """A (in_k, out_k) weight per block and a bias per output."""
        return {
            "weight": (self.groups, self.group_in, self.group_out),
            "bias": (1, self.out_features),
        }

    def initial(self, name: str, generator: torch.Generator, rho: float) -> torch.Tensor:
        """PyTorch's default initial value for the fan-in of one block."""
        return _uniform(self.loc_shapes()[name], self.group_in, generator)

    def _by_group(self, x: torch.Tensor) -> torch.Tensor:
        """(S, B, K n) as (S K, B, n), block k of seed s at row s K + k."""
        S, B = x.shape[:2]
        return x.view(S, B, self.groups, -1).transpose(1, 2).reshape(S * self.groups, B, -1)

    def _by_seed(self, x: torch.Tensor) -> torch.Tensor:
        """The inverse of ``_by_group``: (S K, B, n) as (S, B, K n)."""
        B, n = x.shape[1:]
        return x.view(-1, self.groups, B, n).transpose(1, 2).reshape(-1, B, self.groups * n)

    def _weights(self, loc: Params) -> torch.Tensor:
        """The blocks' weights as (S K, in_k, out_k)."""
        return loc["weight"].reshape(-1, self.group_in, self.group_out)

    def forward(
        self, loc: Params, scale: Params, x: torch.Tensor, noise: Noise, eps
    ) -> torch.Tensor:
        """Return block k of x times block k's weight, plus the bias, (S, B, K out_k)."""
        return self.sample_forward(loc, scale, x, eps)[0]  # theta = phi whatever the noise

    def sample_forward(self, loc: Params, scale: Params, x: torch.Tensor, eps) -> tuple:
        """The ``SAMPLE`` pass (theta = phi) and what ``sample_backward`` needs: (out, saved)."""
        grouped = self._by_group(x)
        out = self._by_seed(torch.bmm(grouped, self._weights(loc))).add_(loc["bias"])
        return out, (grouped,)

    def sample_backward(
        self,
        loc: Params,
        scale: Params,
        saved: tuple,
        dout: torch.Tensor,
        grads: tuple[Params, Params],
        input_grad: bool = True,
    ) -> torch.Tensor | None:
        """Block by block a Dirac layer's gradients: dL/dW_k = x_k^T dout_k, dL/db = sum_B dout.

        Returns dL/dx, block k = dout_k W_k^T (None unless ``input_grad``).
        """
        (grouped,) = saved
        grad_loc, _ = grads
        dout_grouped = self._by_group(dout)
        grad_weight = outer_sums(grouped, dout_grouped)
        grad_loc["weight"].copy_(grad_weight.view_as(grad_loc["weight"]))
        torch.sum(dout, dim=1, keepdim=True, out=grad_loc["bias"])
        if not input_grad:
            return None
        return self._by_seed(torch.bmm(dout_grouped, self._weights(loc).transpose(1, 2)))

    def held_weights(self, loc: Params, scale: Params) -> tuple[torch.Tensor, torch.Tensor]:
        """(W, b) with W the block-diagonal matrix of the blocks, (S, K in_k, K out_k)."""
        weight = torch.stack([torch.block_diag(*blocks) for blocks in loc["weight"]])
        return weight, loc["bias"]
