"""Can a fused C++ kernel give torch's float32 results bit for bit? A probe on softplus.

    python -m bench.exact_kernels [--sizes 7 1000 80000]

Fusing a step's elementwise chains into one loop would cut its per-op dispatch, but the shipped
reference results hold only while every float32 rounding stays as it is. This probe builds, with
g++ alone (no ``torch.utils.cpp_extension``), a loop that computes softplus(x) = log1p(exp(x)) as
torch 2.13's CPU kernels do on an AVX2 machine: ``exp`` through MKL's VML (``vsExp``, which
libtorch_cpu exports), ``log1p`` through ATen's ``Vectorized<float>`` (SLEEF), the last partial
vector through the vector function as well (a scalar ``std::log1p`` there rounds differently).
It prints the build time, the number of elements that differ from ``torch.log1p(torch.exp(x))``
over many sizes, and each size's time against the two torch ops.

It measures; nothing in the package uses it. Where the machine's torch dispatches other than
AVX2 kernels (``torch.backends.cpu.get_cpu_capability()``) the comparison says nothing about
this build, so it stops.
"""

from __future__ import annotations

import argparse
import ctypes
import subprocess
import tempfile
import time
from pathlib import Path

import torch

from bench.agents import best_time

SOURCE = r"""
#include <ATen/cpu/vec/vec.h>
#include <algorithm>
using Vec = at::vec::Vectorized<float>;
extern "C" void vsExp(int n, const float* a, float* r);
extern "C" void softplus(const float* in, float* out, long n) {
  vsExp((int)n, in, out);
  for (long i = 0; i < n; i += Vec::size()) {
    long m = std::min<long>(Vec::size(), n - i);
    Vec::loadu(out + i, m).log1p().store(out + i, m);
  }
}
"""
FLAGS = ["-O3", "-mavx2", "-mfma", "-DCPU_CAPABILITY_AVX2", "-DCPU_CAPABILITY=AVX2"]
FLAGS += ["-ffp-contract=off", "-fPIC", "-shared", "-std=c++17"]


def build(folder: Path) -> tuple[ctypes.CDLL, float]:
    """The probe's shared library, built in ``folder``, and the seconds the build took."""
    torch_dir = Path(torch.__file__).parent
    source, library = folder / "softplus.cpp", folder / "softplus.so"
    source.write_text(SOURCE)
    command = ["g++", *FLAGS, f"-I{torch_dir / 'include'}", str(source), "-o", str(library)]
    command += [f"-L{torch_dir / 'lib'}", "-ltorch_cpu", "-lc10"]
    start = time.perf_counter()
    subprocess.run(command, check=True)
    return ctypes.CDLL(str(library)), time.perf_counter() - start


def fused(library: ctypes.CDLL, x: torch.Tensor) -> torch.Tensor:
    out = torch.empty_like(x)
    library.softplus(ctypes.c_void_p(x.data_ptr()), ctypes.c_void_p(out.data_ptr()), x.numel())
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[7, 100, 1000, 20_403, 80_000])
    args = parser.parse_args()
    capability = torch.backends.cpu.get_cpu_capability()
    if capability != "AVX2":
        raise SystemExit(f"torch dispatches {capability} kernels here; the probe is for AVX2")
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as folder:
        library, seconds = build(Path(folder))
        print(f"g++ build: {seconds:.1f} s")
        generator, differing, total = torch.Generator().manual_seed(0), 0, 0
        for n in [*range(1, 70), 1000, 20_403, 123_457]:
            for _ in range(5):
                x = torch.randn(n, generator=generator) * 4 - 3
                differing += int((fused(library, x) != torch.log1p(torch.exp(x))).sum())
                total += n
        print(f"elements that differ from torch.log1p(torch.exp(x)): {differing} of {total:,}")
        print("  size  torch us  fused us  ratio")
        for n in args.sizes:
            x = torch.randn(n, generator=generator)
            ours = best_time(lambda x=x: fused(library, x), calls=200)
            theirs = best_time(lambda x=x: torch.log1p(torch.exp(x)), calls=200)
            print(f"  {n:6}  {theirs * 1e6:8.1f}  {ours * 1e6:8.1f}  {theirs / ours:5.2f}")


if __name__ == "__main__":
    main()
