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


def _integer_wanted(low: int | None) -> str:
    return "an integer" if low is None else "a positive integer" if low == 1 else f"an integer >= {low}"


def integer(name: str, value: Any, low: int | None = None) -> int:
    """``value`` as an int (``>= low`` when given); a bool, a float or a string is refused."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or (low is not None and value < low):
        raise ValueError(f"{name} must be {_integer_wanted(low)}, got {value!r}")
    return int(value)


def optional_integer(name: str, value: Any, low: int | None = None) -> int | None:
    return None if value is None else integer(name, value, low)


def number(name: str, value: Any, low: float | None = None, strict: bool = False, inf: bool = False,
           note: str = "") -> float:
    """``value`` as a float: finite (``inf``: +inf passes too; NaN never) and ``>= low`` (``strict``:
    ``> low``) when given. ``note`` is added to the message (e.g. "inf: no cap")."""
    wanted = ("a positive number" if (low == 0 and strict) else "a finite number" if low is None
              else f"a number {'>' if strict else '>='} {low:g}") + (f" ({note})" if note else "")
    ok = not isinstance(value, bool) and isinstance(value, numbers.Real)
    if ok:
        v = float(value)
        ok = not math.isnan(v) and (math.isfinite(v) or (inf and v > 0)) and (
            low is None or (v > low if strict else v >= low))
    if not ok:
        raise ValueError(f"{name} must be {wanted}, got {value!r}")
    return float(value)


def sampling(k: Any, samples: Any, steps: Any, seed: Any, batch_size: Any) -> tuple[int, int, int | None, int, int]:
    """The sampler's arguments of ``predict`` and ``evaluate``, checked (``batch_size`` may be None)."""
    return (integer("k", k, 1), integer("samples", samples, 1), optional_integer("steps", steps, 1),
            integer("seed", seed), optional_integer("batch_size", batch_size, 1))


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
