"""Exercise checks, one module per lesson: `from interfuser_lite.checks.lesson01 import check, hint, solution`.

`check.NAME(your_function)` returns a `CheckResult` (outcome not_attempted, crashed,
wrong_type, wrong_shape, wrong_dtype, wrong_values, timeout or correct) that displays as a
coloured box in a notebook; `hint.NAME(n)` prints hint n; `solution.NAME()` prints the
solved cell. The framework is `_core.py`; tests/test_checks.py tests every check.
"""
