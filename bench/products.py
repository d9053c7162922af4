"""A weight gradient x^T dout two ways, on the layer shapes of the package's networks.

    python -m bench.products

For x (S, 64, in) and dout (S, 64, out), ``torch.bmm(x^T, dout)`` and ``torch.bmm(dout^T, x)^T``
are the same sums (the script says whether the bits agree: on most shapes, not all), but this
machine's BLAS is several times slower on the first when ``out`` is a few actions: the output
layers, whose gradient ``ge_agents.posteriors.outer_sums`` therefore takes the second way.
Best of 5 rounds of the mean over 50 calls, one torch thread.
"""

from __future__ import annotations

import torch

from bench.agents import best_time

SHAPES = [(100, 2), (100, 3), (100, 20), (100, 100), (2, 100)]  # (in, out)
SEEDS = [1, 4, 8]


def main() -> None:
    """Print both ways' times and whether their bits agree, per shape and number of seeds."""
    torch.set_num_threads(1)
    print("seeds   in  out  x^T dout us  (dout^T x)^T us  ratio  same bits")
    for seeds in SEEDS:
        for n_in, n_out in SHAPES:
            x, dout = torch.randn(seeds, 64, n_in), torch.randn(seeds, 64, n_out)
            direct = best_time(lambda x=x, dout=dout: torch.bmm(x.transpose(1, 2), dout))
            swapped = best_time(
                lambda x=x, dout=dout: torch.bmm(dout.transpose(1, 2), x).transpose(1, 2)
            )
            same = torch.equal(
                torch.bmm(x.transpose(1, 2), dout),
                torch.bmm(dout.transpose(1, 2), x).transpose(1, 2),
            )
            print(
                f"{seeds:5} {n_in:4} {n_out:4}  {direct * 1e6:11.1f}  {swapped * 1e6:15.1f}  "
                f"{direct / swapped:5.2f}  {same}"
            )


if __name__ == "__main__":
    main()
