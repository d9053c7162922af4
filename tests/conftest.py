import torch

# One thread is faster for these tiny networks (DEVELOPERS.md) and keeps timings steady.
torch.set_num_threads(1)
