"""Where a closed-loop drive's compute goes: CPU and wall seconds of the sensors, the preprocessing,
the model and the safety controller, the rest (the world, the metrics, the agent's glue) by difference.

    with ComputeSplit() as split:
        run_route(...)            # or evaluate.drive / evaluate.run_one
    print(split.text())           # sensors 41% (12.3 ms per simulated s) ...

It times the public functions of `TIMED` wherever they are called from, by wrapping them for the
duration of the `with` block (the original functions come back on exit), in this process only
(the workers of `evaluate --workers N` time nothing back). A function another timed one calls is
counted once, by the outer one. `benchmarks/closed_loop.py` applies this same
file to another revision's package, so a name that tree lacks is skipped (`untimed`).
"""
from __future__ import annotations

import functools
import importlib
import time

# (category, module, attribute path) of the functions timed.
TIMED = (
    ("sensors", "interfuser_lite.sensors", "SensorRig.__call__"),
    ("preprocess", "interfuser_lite.preprocess", "crop_views"),
    ("preprocess", "interfuser_lite.preprocess", "lidar_bev"),
    ("preprocess", "interfuser_lite.preprocess", "to_model_input"),
    ("model", "interfuser_lite.model.interfuser", "InterFuserLite.forward"),
    ("controller", "interfuser_lite.driving.safety_controller", "SafetyController.plan_speed"),
    ("controller", "interfuser_lite.driving.safety_controller", "SafetyController.act"),
)
CATEGORIES = ("sensors", "preprocess", "model", "controller", "rest")


class ComputeSplit:
    """Context manager: `cpu_s` and `wall_s`, {category: seconds} over the block (module docstring).

    CPU seconds are the process's (`time.process_time`): with one torch thread they are the
    core time the drive cost, less inflated than wall seconds by other jobs on a shared machine.
    """

    def __init__(self) -> None:
        self.cpu_s: dict[str, float] = {}
        self.wall_s: dict[str, float] = {}
        self.untimed: list[str] = []
        self._saved: list[tuple[object, str, object]] = []
        self._depth = 0

    def _wrap(self, category: str, fn):
        @functools.wraps(fn)
        def timed(*args, **kwargs):
            if self._depth:                    # nested in a timed call: counted there
                return fn(*args, **kwargs)
            self._depth += 1
            c, w = time.process_time(), time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.cpu_s[category] += time.process_time() - c
                self.wall_s[category] += time.perf_counter() - w
                self._depth -= 1
        return timed

    def __enter__(self) -> ComputeSplit:
        self.cpu_s = dict.fromkeys(CATEGORIES, 0.0)
        self.wall_s = dict.fromkeys(CATEGORIES, 0.0)
        for category, module, path in TIMED:
            try:
                owner = importlib.import_module(module)
                *parents, name = path.split(".")
                for p in parents:
                    owner = getattr(owner, p)
                fn = getattr(owner, name)
            except (ImportError, AttributeError):
                self.untimed.append(f"{module}.{path}")
                continue
            self._saved.append((owner, name, fn))
            setattr(owner, name, self._wrap(category, fn))
        self._start = (time.process_time(), time.perf_counter())
        return self

    def __exit__(self, *exc) -> None:
        cpu, wall = time.process_time() - self._start[0], time.perf_counter() - self._start[1]
        for owner, name, fn in reversed(self._saved):
            setattr(owner, name, fn)
        self._saved.clear()
        self.cpu_s["rest"] = cpu - sum(v for k, v in self.cpu_s.items() if k != "rest")
        self.wall_s["rest"] = wall - sum(v for k, v in self.wall_s.items() if k != "rest")

    def text(self, sim_s: float | None = None) -> str:
        """One line: each category's share of the CPU time, and with `sim_s` (simulated seconds
        driven) its CPU milliseconds per simulated second."""
        total = sum(self.cpu_s.values()) or 1.0
        parts = []
        for k, v in self.cpu_s.items():
            per = f" ({1000 * v / sim_s:.0f} ms per simulated s)" if sim_s else ""
            parts.append(f"{k} {100 * v / total:.0f}%{per}")
        return f"{total:.1f} CPU s: " + ", ".join(parts)
