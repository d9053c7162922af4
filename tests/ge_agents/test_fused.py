"""The fused passes over phi give the torch fallback's numbers bit for bit, and are used here."""

import contextlib

import pytest
import torch

from ge_agents import fused
from ge_agents.posteriors import softplus
from tests.ge_agents.helpers import run_lockstep

ROWS, WIDTH, STRIDE = 5, 15402, 30848  # a GE network's 5 seeds: 15,402 widths in rows of phi


@contextlib.contextmanager
def torch_ops():
    """The body runs with the torch fallback; then the library loads again."""
    fused.enable(False)
    try:
        yield
    finally:
        fused.enable(True)


def both_ways(compute):
    """``compute()`` with the library (where it runs) and with the torch fallback."""
    fast = compute()
    with torch_ops():
        return fast, compute()


def test_the_library_builds_and_is_used_where_it_reproduces_torch():
    reason = fused._unsupported()
    assert fused.status() == ("on" if not reason else f"off: {reason}")
    if not reason:  # this project's machines: x86-64 Linux, torch 2.13.0 on AVX2, g++
        assert fused.build().exists()


def test_turned_off_it_says_so():
    with torch_ops():
        assert fused.status() == "off: turned off by enable(False)"
        assert not fused._fusable([torch.zeros(2, 3)])


def phi_like(generator, rows=ROWS, width=WIDTH, stride=STRIDE, mean=0.0, scale=3.0):
    """Two (rows, width) blocks of one phi-shaped tensor: loc-like and scale-like views."""
    phi = torch.randn(rows, 2 * stride, generator=generator).mul_(scale).add_(mean)
    return phi[:, :width], phi[:, stride : stride + width]


def all_three(generator, precision, weight, rows=ROWS, width=WIDTH, stride=STRIDE):
    """Every fused function's results on one sample, from the library or the fallback."""
    loc, rho = phi_like(generator, rows, width, stride)
    rho.sub_(4).mul_(3)  # sigmas from ~1e-16 up, some rho above the threshold of 20
    rho[0, :3] = torch.tensor([25.0, 20.0, -90.0])
    sigma, variance = phi_like(generator, rows, width, stride)
    fused.softplus(rho, sigma, variance)
    logs, moments = fused.neg_kl_terms(sigma, loc, precision)
    grad_loc, grad_scale = phi_like(generator, rows, width, stride)
    fused.kl_gradient(grad_loc, grad_scale, sigma, loc, rho, precision, weight)
    return [sigma, variance, logs, moments, grad_loc, grad_scale]


@pytest.mark.parametrize("prior", [True, False], ids=["gaussian-prior", "flat-prior"])
@pytest.mark.parametrize("weights", ["per-seed", "shared", "none"])
@pytest.mark.parametrize("width", [WIDTH, 7, 64])  # tails of 10, all tail, none
def test_each_fused_pass_equals_the_torch_ops_it_replaces(prior, weights, width):
    assert fused.status() == "on" or fused._unsupported()

    def compute():
        generator = torch.Generator().manual_seed(width)
        precision = torch.rand(width, generator=generator) * 100 if prior else None
        weight = {
            "per-seed": torch.rand(ROWS, generator=generator),
            "shared": torch.rand(1, generator=generator),
        }
        return all_three(generator, precision, weight.get(weights), width=width)

    for ours, theirs in zip(*both_ways(compute), strict=True):
        assert (ours is None) == (theirs is None)
        if ours is not None:  # bit for bit, NaN where the fallback gives NaN (1 / 0 - inf)
            torch.testing.assert_close(ours, theirs, rtol=0, atol=0, equal_nan=True)


@pytest.mark.parametrize("batch", [64, 1])  # a step's minibatch; acting (100 = 6 x 16 + 4)
def test_a_gaussian_layers_outputs_equal_the_torch_ops(batch):
    def compute():
        generator = torch.Generator().manual_seed(batch)
        mean, variance = (torch.randn(ROWS, batch, 100, generator=generator) for _ in "mv")
        noise = torch.randn(ROWS, batch * 100 + 36, generator=generator)  # rows apart
        eps = noise[:, : batch * 100].view(ROWS, batch, 100)
        std = variance.abs_()
        return fused.sample_outputs(mean, std, eps), std

    for ours, theirs in zip(*both_ways(compute), strict=True):
        assert torch.equal(ours, theirs)


def test_autograd_and_float64_take_the_torch_ops():
    rho = torch.zeros(2, 8, requires_grad=True)
    assert not fused._fusable([rho]), "a tensor under autograd"
    assert not fused._fusable([torch.zeros(2, 8, dtype=torch.float64)]), "float64"
    assert not fused._fusable([torch.zeros(2, 8), torch.zeros(2, 16)[:, ::2]]), "strided rows"
    assert not fused._fusable([torch.zeros(8)]), "one row, not a batch of rows"


def kl_gradient_of(rows, width, stride, precision_shape=None, weights=None):
    """grad_loc, grad_scale after ``kl_gradient`` on a fixed sample: rows of ``width`` floats,
    ``stride`` apart (back to back where they are equal)."""
    generator = torch.Generator().manual_seed(width)

    def block(scale=3.0):
        return torch.randn(rows, stride, generator=generator).mul_(scale)[:, :width]

    grad_loc, grad_scale, loc, rho = block(), block(), block(), block()
    sigma = block().copy_(torch.nn.functional.softplus(rho))
    precision = None
    if precision_shape is not None:
        precision = torch.rand(precision_shape, generator=generator) + 1
    weight = torch.rand(rows if weights is None else weights, generator=generator)
    fused.kl_gradient(grad_loc, grad_scale, sigma, loc, rho, precision, weight)
    return grad_loc, grad_scale


@pytest.mark.parametrize("width", [13, 7, 15402])
def test_rows_back_to_back_take_the_torch_ops(width):
    """torch runs back-to-back rows as one long row, with one scalar tail: the library does not."""
    fast, slow = both_ways(lambda: kl_gradient_of(5, width, stride=width, precision_shape=width))
    for ours, theirs in zip(fast, slow, strict=True):
        assert torch.equal(ours, theirs)


def test_broadcast_operands_take_the_torch_ops():
    one_precision = both_ways(lambda: kl_gradient_of(3, 40, 64, precision_shape=1))
    assert all(torch.equal(a, b) for a, b in zip(*one_precision, strict=True))
    with pytest.raises(RuntimeError):  # two weights for three seeds: torch refuses, so do we
        kl_gradient_of(3, 40, 64, precision_shape=40, weights=2)
    generator = torch.Generator().manual_seed(0)
    mean, std = (torch.randn(2, 50, 16, generator=generator).abs_() for _ in "ms")
    eps = torch.randn(2, 1, 16, generator=generator)  # one noise row for all 50 inputs
    expected = torch.addcmul(mean, std.sqrt(), eps)  # broadcast
    assert torch.equal(fused.sample_outputs(mean, std, eps), expected)


def test_outputs_are_float32_whatever_the_default_dtype():
    sigma, loc = phi_like(torch.Generator().manual_seed(0), rows=2, width=40, stride=64)
    sigma.abs_()
    precision = torch.rand(40) + 1
    default = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)
    try:
        fast, slow = both_ways(lambda: fused.neg_kl_terms(sigma, loc, precision))
    finally:
        torch.set_default_dtype(default)
    for ours, theirs in zip(fast, slow, strict=True):
        assert ours.dtype == torch.float32 and torch.equal(ours, theirs)


@pytest.mark.skipif(bool(fused._unsupported()), reason="the library is not built on this machine")
def test_a_damaged_cached_library_is_rebuilt(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    library = fused.build()
    size = library.stat().st_size
    with open(library, "r+b") as file:  # as a crash in the middle of a copy would leave it
        file.truncate(size // 2)
    assert fused.build() == library and library.stat().st_size == size
    library.with_suffix(".sha256").unlink()  # a library whose digest was never written
    assert fused.build() == library and library.with_suffix(".sha256").exists()


def test_a_failed_build_or_check_falls_back_with_a_warning(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    broken = tmp_path / "fused.cpp"
    broken.write_text("this is not C++\n")
    monkeypatch.setattr(fused, "SOURCE", broken)
    monkeypatch.setattr(fused, "_unsupported", lambda: "")
    try:
        fused.enable(True)
        with pytest.warns(UserWarning, match="g\\+\\+ failed to build it"):
            assert fused.status().startswith("off: g++ failed to build it (")
        monkeypatch.undo()
        monkeypatch.setattr(fused, "_self_check", lambda: 1 / 0)
        fused.enable(True)
        with pytest.warns(UserWarning, match="its check against torch's ops failed"):
            assert fused.status().startswith("off: its check against torch's ops failed")
        assert not fused._fusable([torch.zeros(2, 3)])
    finally:
        monkeypatch.undo()
        fused.enable(True)


def count_library_calls(monkeypatch):
    """Count the library's calls by function name (none where it is off)."""
    calls = {}
    if fused.status() != "on":
        return calls
    real = fused._library

    class Counting:
        def __getattr__(self, name):
            calls[name] = calls.get(name, 0) + 1
            return getattr(real, name)

    monkeypatch.setattr(fused, "_library", Counting())
    return calls


@pytest.mark.parametrize("algorithm", ["ge", "ge-paper", "ge-categorical", "ddpg-ge"])
def test_training_steps_are_the_same_with_the_library_and_without(algorithm, monkeypatch):
    """Two seeds in lockstep, 300 steps with ~100 updates, each way: every bit of phi agrees."""
    calls = count_library_calls(monkeypatch)
    fast_actions, fast = run_lockstep(algorithm, [2, 5], 300, {"learning_starts": 200})
    monkeypatch.undo()
    with torch_ops():
        slow_actions, slow = run_lockstep(algorithm, [2, 5], 300, {"learning_starts": 200})
    if not fused._unsupported():
        for name in ("ge_softplus", "ge_kl_gradient", "ge_neg_kl_terms", "ge_sample_outputs"):
            assert calls.get(name, 0) > 100, name
    assert (fast_actions == slow_actions).all()
    for a, b in zip(fast.online.parameters(), slow.online.parameters(), strict=True):
        assert torch.equal(a, b)


def test_softplus_squares_only_into_its_out():
    with pytest.raises(ValueError, match="square= needs out="):
        softplus(torch.zeros(3), square=torch.empty(3))
