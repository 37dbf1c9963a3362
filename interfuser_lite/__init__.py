"""interfuser_lite: the InterFuser driving system (Shao et al., CoRL 2022), CPU-sized.

Data flows one way: world -> sensors -> bev/preprocess -> labels -> data -> model -> driving/decode
-> training/ -> driving/ (tracker -> safe_distance -> safety_lp -> safety_controller -> agent) -> evaluate
(docs/ARCHITECTURE.md; viz draws beside it). The contract: docs/DESIGN.md.
"""
from __future__ import annotations

import os

__version__ = "0.1.0"


def fast_mode() -> bool:
    """True when INTERFUSER_FAST=1: notebooks and CLIs shrink data and epochs for CI."""
    return os.environ.get("INTERFUSER_FAST", "0") not in ("", "0", "false", "False")
