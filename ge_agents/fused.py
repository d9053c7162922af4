"""The passes a Gaussian network makes over all of its widths, fused into one loop each.

A GE step maps every rho of phi to sigma and sigma^2, sums the summands of -KL(q || p), adds the
KL term's gradient and multiplies by d sigma / d rho: about twenty torch ops over tensors of all
the widths of every seed. Each function here does one such chain in one call of a small C++
library (``fused.cpp``) where it can, else with the torch ops it replaces (the fallback). The
library computes what those torch ops compute bit for bit (it calls the functions torch's kernels
call and rounds where they round), so a run gives the same numbers either way
(``tests/ge_agents/test_fused.py`` compares the two op by op and over training steps).

The library is used where that equality is known to hold: torch 2.13.0 running its AVX2 kernels
on x86-64 Linux with one thread, float32 tensors. It is built with ``g++`` on first use (a few
seconds) into ``$XDG_CACHE_HOME/ge-exploration`` (``~/.cache`` by default), under a name that
hashes the source, the flags and torch's version (a file whose SHA-256 does not match the one
written beside it is rebuilt), and checked against the fallback once per process before it is
used. ``GE_FUSED=0`` turns it off; where it cannot be built or its check fails, the fallback
runs and a warning says why. ``python -c "from ge_agents import fused; fused.main()"`` builds it
and says whether it is in use (``make test`` and ``make demo`` do so in their set-up).
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

import torch

SOURCE = Path(__file__).with_name("fused.cpp")
TORCH_VERSION = "2.13.0"
"""The torch whose kernels the library reproduces; other versions may round otherwise."""
FLAGS = ["-O3", "-mavx2", "-mfma", "-DCPU_CAPABILITY_AVX2", "-DCPU_CAPABILITY=AVX2"]
FLAGS += ["-ffp-contract=off", "-fPIC", "-shared", "-std=c++17", "-w"]
SOFTPLUS_THRESHOLD = 20.0  # torch's: above it softplus(rho) rounds to rho in float32
BUILD_TIMEOUT_S = 300
VML_MAX_LENGTH = 2**31  # VML takes 32-bit lengths; torch splits longer arrays, the library doesn't

_library: ctypes.CDLL | None = None
_state = "unloaded"  # "unloaded", "on" or the reason it is off


# ---- the three fused passes ---------------------------------------------------------------------


def softplus(rho: torch.Tensor, sigma: torch.Tensor, variance: torch.Tensor | None) -> None:
    """Write sigma = log(1 + exp(rho)) (rho itself above 20) and, if given, sigma^2.

    The three are (S, n) views with the same strides (blocks of phi-shaped tensors).
    """
    if _fusable([rho, sigma, variance]):
        _library.ge_softplus(*_pointers(rho, sigma, variance), *_rows(rho))
        return
    torch.clamp(rho, max=SOFTPLUS_THRESHOLD, out=sigma)
    torch.maximum(sigma.exp_().log1p_(), rho, out=sigma)
    if variance is not None:
        torch.square(sigma, out=variance)


def neg_kl_terms(
    sigma: torch.Tensor, loc: torch.Tensor, precision: torch.Tensor | None
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """The summands of -KL(q || p) per seed: log(sigma), and (mu^2 + sigma^2) precision if given.

    ``sigma`` and ``loc`` are (S, n) views with the same strides, ``precision`` (n,); the
    summands come back as new contiguous (S, n) tensors.
    """
    if _fusable([sigma, loc], precision) and _one_per_width(precision, sigma):
        logs = torch.empty(sigma.shape, dtype=torch.float32)
        moments = None if precision is None else torch.empty(sigma.shape, dtype=torch.float32)
        rows, n, stride = _rows(sigma)
        pointers = _pointers(sigma, loc, precision, logs, moments)
        _library.ge_neg_kl_terms(*pointers, rows, n, stride)
        return logs, moments
    logs = sigma.log()
    if precision is None:
        return logs, None
    return logs, (loc.square() + sigma.square()) * precision


def kl_gradient(
    grad_loc: torch.Tensor,
    grad_scale: torch.Tensor,
    sigma: torch.Tensor,
    loc: torch.Tensor,
    rho: torch.Tensor,
    precision: torch.Tensor | None,
    weight: torch.Tensor | None,
) -> None:
    """Finish a Gaussian network's gradient in place: add the KL term's, then map it to rho.

    Unless ``weight`` (one per seed, (S,) or (1,)) is None, add ``weight`` times d(-KL)/d(mu,
    sigma) = (-mu precision, 1 / sigma - sigma precision) (no precision: the flat prior, 1 /
    sigma alone); then multiply the scales' gradient by d sigma / d rho = sigmoid(rho). All but
    ``weight`` and ``precision`` (n,) are (S, n) views with the same strides.
    """
    if weight is not None:
        weight = weight.view(-1, 1)
    fusable = _fusable([grad_loc, grad_scale, sigma, loc, rho], precision, weight)
    if fusable and _one_per_width(precision, sigma) and _one_per_row(weight, sigma):
        rows, n, stride = _rows(sigma)
        scratch = torch.empty(n, dtype=torch.float32)
        pointers = _pointers(grad_loc, grad_scale, sigma, loc, rho, precision, weight)
        weight_stride = 0 if weight is None or weight.shape[0] == 1 else weight.stride(0)
        _library.ge_kl_gradient(*pointers, weight_stride, scratch.data_ptr(), rows, n, stride)
        return
    if weight is not None:
        grad_scale.addcmul_(sigma.reciprocal(), weight)
        if precision is not None:
            grad_loc.addcmul_(loc * precision, weight, value=-1.0)
            grad_scale.addcmul_(sigma * precision, weight, value=-1.0)
    grad_scale.mul_(torch.sigmoid(rho))


def sample_outputs(mean: torch.Tensor, std: torch.Tensor, eps: torch.Tensor) -> torch.Tensor:
    """A Gaussian layer's outputs mean + sqrt(v) eps, given mean and v (in ``std``).

    ``std`` becomes sqrt(v) in place. All three are (S, B, out), ``mean`` and ``std`` fresh
    contiguous tensors; the library writes the outputs over ``mean`` and returns it.
    """
    S, B, n = mean.shape
    same_shape = eps.shape == std.shape == mean.shape and mean.numel() < VML_MAX_LENGTH
    if same_shape and eps.stride()[1:] == (n, 1) and _plain(eps) and _fusable([], mean, std):
        _library.ge_sample_outputs(*_pointers(mean, std, eps), S, B * n, eps.stride(0))
        return mean
    return torch.addcmul(mean, std.sqrt_(), eps)


# ---- when the library is used -------------------------------------------------------------------


def _fusable(rows: list[torch.Tensor | None], *others: torch.Tensor | None) -> bool:
    """Whether the library computes this call as torch would.

    It does for float32 CPU tensors without autograd, with one torch thread, where the (S, n)
    tensors ``rows`` share their layout (rows of n floats, the same stride between rows, gaps
    between them: torch runs back-to-back rows as one, with one scalar tail) and ``others`` are
    contiguous. (Plain loops: this runs several times a step.)
    """
    if _state != "on":
        if _state != "unloaded":
            return False
        load()
    if _library is None or torch.get_num_threads() != 1:
        return False
    if rows:
        if rows[0].dim() != 2:
            return False
        shape, strides = rows[0].shape, (rows[0].stride(0), 1)
        if (shape[0] > 1 and strides[0] <= shape[1]) or shape[1] >= VML_MAX_LENGTH:
            return False
    for t in rows:
        if t is not None and not (_plain(t) and t.shape == shape and t.stride() == strides):
            return False
    for t in others:
        if t is not None and not (_plain(t) and t.is_contiguous()):
            return False
    return True


def _plain(t: torch.Tensor) -> bool:
    """A float32 CPU tensor outside autograd."""
    return t.dtype == torch.float32 and not t.requires_grad and t.is_cpu


def _one_per_width(precision: torch.Tensor | None, rows: torch.Tensor) -> bool:
    """Whether ``precision`` is None or has one entry per column of ``rows`` (no broadcast)."""
    return precision is None or precision.shape == rows.shape[1:]


def _one_per_row(weight: torch.Tensor | None, rows: torch.Tensor) -> bool:
    """Whether the column ``weight`` is None or has one entry per row of ``rows``, or one."""
    return weight is None or weight.shape[0] in (1, rows.shape[0])


def _rows(t: torch.Tensor) -> tuple[int, int, int]:
    """(rows, row length, row stride) of an (S, n) view."""
    return t.shape[0], t.shape[1], t.stride(0)


def _pointers(*tensors: torch.Tensor | None) -> list[int | None]:
    """The addresses of the tensors' first elements (None: a null pointer)."""
    return [None if t is None else t.data_ptr() for t in tensors]


def status() -> str:
    """The library's state: "on" where it is in use, else "off: " and the reason."""
    if _state == "unloaded":
        load()
    return _state


def enable(on: bool = True) -> None:
    """Use the library (if it loads and checks out) or force the torch fallback."""
    global _library, _state
    _library, _state = None, "unloaded" if on else "off: turned off by enable(False)"


def load() -> None:
    """Build the library if needed, load it and check it against the fallback; set ``status``."""
    global _library, _state
    reason = _unsupported()
    if reason:
        _library, _state = None, f"off: {reason}"
        return
    try:
        library = _declare(ctypes.CDLL(str(build())))
    except subprocess.CalledProcessError as error:  # g++'s last line says why
        last_line = error.stderr.decode(errors="replace").strip().rpartition("\n")[2]
        _turn_off(f"g++ failed to build it ({last_line or error})")
        return
    except (OSError, RuntimeError, AttributeError, subprocess.SubprocessError) as error:
        _turn_off(f"it could not be built or loaded ({error})")
        return
    _library, _state = library, "on"
    try:
        problem = _self_check()
    except Exception as error:  # a set-up the check cannot run in (another default device...)
        problem = f"its check against torch's ops failed ({error})"
    except BaseException:  # interrupted: check again on the next call
        _library, _state = None, "unloaded"
        raise
    if problem:
        _turn_off(problem)


def _turn_off(reason: str) -> None:
    """Use the torch fallback from now on, and warn why."""
    global _library, _state
    _library, _state = None, f"off: {reason}"
    warnings.warn(f"ge_agents.fused: {_state}; using torch ops", stacklevel=3)


def _unsupported() -> str:
    """Why the library cannot reproduce torch's kernels on this machine ('' if it can)."""
    if os.environ.get("GE_FUSED", "1") == "0":
        return "GE_FUSED=0"
    if sys.platform != "linux" or platform.machine() != "x86_64":
        return f"built for x86-64 Linux, not {sys.platform} {platform.machine()}"
    if torch.__version__.split("+")[0] != TORCH_VERSION:
        return f"written for torch {TORCH_VERSION}, not {torch.__version__}"
    capability = torch.backends.cpu.get_cpu_capability()
    if capability != "AVX2":
        return f"torch runs its {capability} kernels here, the library reproduces the AVX2 ones"
    if shutil.which("g++") is None:
        return "no g++ to build it with"
    return ""


def build() -> Path:
    """The library's path, built with g++ if no build of this source and torch is cached."""
    torch_dir = Path(torch.__file__).parent
    source = SOURCE.read_bytes()
    toolchain = " ".join([*FLAGS, torch.__version__, str(torch_dir)])
    key = hashlib.sha256(source + toolchain.encode()).hexdigest()
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "ge-exploration"
    library = cache / f"fused-{key[:16]}.so"
    digest = library.with_suffix(".sha256")  # a truncated library would crash the loader
    if library.exists() and digest.exists() and digest.read_text() == _sha256(library):
        return library
    cache.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=cache) as folder:  # then renames: builds may race
        built, built_digest = Path(folder) / library.name, Path(folder) / digest.name
        command = ["g++", *FLAGS, f"-I{torch_dir / 'include'}", str(SOURCE), "-o", str(built)]
        command += [f"-L{torch_dir / 'lib'}", f"-Wl,-rpath,{torch_dir / 'lib'}"]
        command += ["-ltorch_cpu", "-lc10"]
        subprocess.run(command, check=True, capture_output=True, timeout=BUILD_TIMEOUT_S)
        with open(built, "rb") as file:
            os.fsync(file.fileno())
        built_digest.write_text(_sha256(built))
        os.replace(built, library)
        os.replace(built_digest, digest)  # last: a library without its digest is rebuilt
    return library


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _declare(library: ctypes.CDLL) -> ctypes.CDLL:
    """Set the argument types of the library's functions."""
    p, n = ctypes.c_void_p, ctypes.c_long  # float arrays, passed as addresses
    library.ge_softplus.argtypes = [p, p, p, n, n, n]
    library.ge_neg_kl_terms.argtypes = [p, p, p, p, p, n, n, n]
    library.ge_kl_gradient.argtypes = [p, p, p, p, p, p, p, n, p, n, n, n]
    library.ge_sample_outputs.argtypes = [p, p, p, n, n, n]
    for name in ("ge_softplus", "ge_neg_kl_terms", "ge_kl_gradient", "ge_sample_outputs"):
        getattr(library, name).restype = None
    return library


def _self_check() -> str:
    """Why the library's results differ from the fallback's on a sample ('' if they do not).

    Run with one torch thread and float32 CPU tensors, as the library is used.
    """
    global _library
    library, threads = _library, torch.get_num_threads()
    generator = torch.Generator().manual_seed(0)
    rows, n, stride = 3, 1000 + 13, 2048  # a tail after the last full vector; strided rows

    def sample(*shape: int) -> torch.Tensor:
        return torch.randn(*shape, generator=generator, dtype=torch.float32, device="cpu")

    phi = sample(rows, 2 * stride).mul_(3).sub_(4)
    rho, loc = phi[:, :n], phi[:, stride : stride + n]
    precision, weight = sample(n).square_().mul_(100), sample(rows).abs_()
    grads = sample(rows, 2 * stride)
    kl_cases = [(precision, weight), (None, weight[:1]), (precision, None)]
    results = []
    torch.set_num_threads(1)
    try:
        for use in (library, None):
            _library = use
            sigma, variance = (torch.empty_like(phi)[:, :n] for _ in range(2))
            softplus(rho, sigma, variance)
            result = {
                "softplus": (sigma, variance),
                "neg_kl_terms": neg_kl_terms(sigma, loc, None),
            }
            result["neg_kl_terms"] += neg_kl_terms(sigma, loc, precision)
            for i, (prior, weights) in enumerate(kl_cases):
                grad = grads.clone()
                kl_gradient(
                    grad[:, :n], grad[:, stride : stride + n], sigma, loc, rho, prior, weights
                )
                result[f"kl_gradient (case {i})"] = (grad,)
            mean, v = (phi[:, i : i + 3 * 100].reshape(rows, 3, 100).clone() for i in (0, 400))
            outputs = sample_outputs(mean, v.abs_(), phi[:, 800:1100].view(rows, 3, 100))
            result["sample_outputs"] = (outputs, v)
            results.append(result)
    finally:
        _library = library
        torch.set_num_threads(threads)
    for name, ours in results[0].items():
        if not all(_equal(a, b) for a, b in zip(ours, results[1][name], strict=True)):
            return f"{name} differs from torch's ops here"
    return ""


def _equal(a: torch.Tensor | None, b: torch.Tensor | None) -> bool:
    return a is b or (a is not None and b is not None and torch.equal(a, b))


def main() -> None:
    """Build the library and say whether this process uses it."""
    load()
    print(f"ge_agents.fused: {status()}")
    if _library is not None:
        print(f"library: {build()}")
