"""The argument checks of the public API, shared by the ``lrvq`` command.

Each check takes a value and the name the caller knows it by, returns the value as the type
the code needs, and raises ``ValueError`` with one message: ``lrvq.load``, ``Forecaster.predict``
and ``lrvq.evaluate`` call them on their arguments, and the command line's option types call
the same functions on the parsed text, so both refuse the same things with the same words.
Strict where Python is loose: ``True`` is not a count and ``1.5`` (or ``2.0``) is not an integer.
"""

from __future__ import annotations

import math
import numbers
import os
from typing import Any

MEMORY_LIMIT_ENV = "LRVQ_MEMORY_LIMIT_GB"
DEFAULT_MEMORY_LIMIT_GB = 8.0


SEED_MAX = 2**63 - 1  # torch generators take 64-bit seeds


def _integer_wanted(low: int | None) -> str:
    return "an integer" if low is None else "a positive integer" if low == 1 else f"an integer >= {low}"


def integer(name: str, value: Any, low: int | None = None, high: int | None = None) -> int:
    """``value`` as an int (``>= low`` and ``<= high`` when given); a bool, a float or a string is refused."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or (low is not None and value < low):
        raise ValueError(f"{name} must be {_integer_wanted(low)}, got {value!r}")
    if high is not None and value > high:
        raise ValueError(f"{name} must be {_integer_wanted(low)} of at most {high}, got {value!r}")
    return int(value)


def optional_integer(name: str, value: Any, low: int | None = None, high: int | None = None) -> int | None:
    return None if value is None else integer(name, value, low, high)


def number(name: str, value: Any, low: float | None = None, strict: bool = False, inf: bool = False,
           note: str = "", below: float | None = None) -> float:
    """``value`` as a float: finite (``inf``: +inf passes too; NaN never) and ``>= low`` (``strict``:
    ``> low``) when given. ``note`` is added to the message (e.g. "inf: no cap")."""
    wanted = ("a positive number" if (low == 0 and strict) else "a finite number" if low is None
              else f"a number {'>' if strict else '>='} {low:g}") + (f" and < {below:g}" if below is not None else "") + (
        f" ({note})" if note else "")
    ok = not isinstance(value, bool) and isinstance(value, numbers.Real)
    if ok:
        v = float(value)
        ok = not math.isnan(v) and (math.isfinite(v) or (inf and v > 0)) and (
            low is None or (v > low if strict else v >= low)) and (below is None or v < below)
    if not ok:
        raise ValueError(f"{name} must be {wanted}, got {value!r}")
    return float(value)


def sampling(k: Any, samples: Any, steps: Any, seed: Any, batch_size: Any) -> tuple[int, int, int | None, int, int]:
    """The sampler's arguments of ``predict`` and ``evaluate``, checked (``batch_size`` may be None)."""
    return (integer("k", k, 1, 1000), integer("samples", samples, 1, 10000), optional_integer("steps", steps, 1, 10000),
            integer("seed", seed, 0, SEED_MAX), optional_integer("batch_size", batch_size, 1, 10**6))


def memory_limit_bytes() -> float:
    """The most memory one sampler call may need: ``$LRVQ_MEMORY_LIMIT_GB`` GB (default 8)."""
    text = os.environ.get(MEMORY_LIMIT_ENV)
    if text is None:
        return DEFAULT_MEMORY_LIMIT_GB * 1e9
    try:
        gb = number(MEMORY_LIMIT_ENV, float(text), 0, strict=True)
    except ValueError:
        raise ValueError(f"{MEMORY_LIMIT_ENV}={text!r} must be a positive number of GB") from None
    return gb * 1e9


_PACKAGE = os.path.dirname(os.path.abspath(__file__))


def warn(message: str, category: type[Warning] = UserWarning) -> None:
    """``warnings.warn`` pointing at the caller's own line: the first frame outside lrvq and
    torch (whose ``no_grad`` wrappers and helpers would otherwise be named), whatever the depth of
    the call inside lrvq. Every warning of the package goes through it."""
    import sys
    import warnings

    level, frame = 1, sys._getframe(1)
    while frame is not None and (os.path.abspath(frame.f_code.co_filename).startswith(_PACKAGE + os.sep)
                                 or f"{os.sep}torch{os.sep}" in frame.f_code.co_filename):
        frame, level = frame.f_back, level + 1
    warnings.warn(message, category, stacklevel=level + 1)
