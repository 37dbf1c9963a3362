"""The course machinery: `build` (solutions/ -> lessons/), `execute` (run notebooks in fresh
kernels), `samples` (frames and drawing helpers the lessons share)."""
