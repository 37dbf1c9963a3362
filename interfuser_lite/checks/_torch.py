"""Check helpers for the lessons that work in torch (03-05): tensors in, tensors out.

`expect_tensor` is `_core.expect_array` for a learner's torch tensor: it names a numpy
array or a list as the wrong type, detaches the tensor and compares it with the reference
without revealing it. `seeded` builds modules and inputs from a fixed seed without
touching the learner's global random state.
"""
from __future__ import annotations

import contextlib
from typing import Any, Iterator, Sequence

import numpy as np
import torch

from interfuser_lite.checks._core import CheckFailure, Diagnosis, expect_array, expect_type


def to_numpy(x: Any) -> np.ndarray:
    """A tensor (any device, with or without grad) or array -> numpy, for comparisons and variants."""
    if torch.is_tensor(x):
        return x.detach().cpu().numpy()
    return np.asarray(x)


def expect_tensor(got: Any, expected: Any, what: str, *, atol: float, rtol: float = 0.0,
                  dtype: str | None = "f", axes: Sequence[str] | None = None,
                  diagnoses: Sequence[Diagnosis] = ()) -> None:
    """Compare the learner's tensor with the reference tensor `expected`.

    dtype: "f" (a float dtype), "b" (bool) or None (any number). Diagnoses may carry
    tensors or arrays as variants; they are compared after `to_numpy`.
    """
    if not torch.is_tensor(got):
        hint = ""
        if isinstance(got, np.ndarray):
            hint = "This lesson works in torch: return a tensor (torch.from_numpy(...) if you used numpy)."
        elif isinstance(got, (list, tuple)):
            hint = "Return one tensor (torch.stack or torch.cat of the pieces)."
        expect_type(got, torch.Tensor, what, hint)
    diagnoses = [Diagnosis(d.message, variant=None if d.variant is None else to_numpy(d.variant),
                           predicate=d.predicate, atol=d.atol) for d in diagnoses]
    expect_array(to_numpy(got), to_numpy(expected), what, atol=atol, rtol=rtol, dtype=dtype, axes=axes,
                 diagnoses=diagnoses)


def expect_pair(got: Any, what: str, names: str = "out, weights") -> tuple[Any, Any]:
    """The learner's function returns two values (e.g. `return out, weights`); unpack them."""
    if not isinstance(got, tuple) or len(got) != 2:
        n = len(got) if isinstance(got, tuple) else 1
        raise CheckFailure("wrong_type", f"{what} should return two values, `return {names}`; got "
                                         f"{n} value{'s' if n != 1 else ''} ({type(got).__name__}).")
    return got


@contextlib.contextmanager
def seeded(seed: int) -> Iterator[None]:
    """torch.manual_seed(seed) inside the block; the caller's random state is restored after it."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        yield


__all__ = ["expect_pair", "expect_tensor", "seeded", "to_numpy"]
