"""JSON-safe copies of results for the summaries the commands write (``summary.json`` of
``aio validate``, ``aio gap``, ``aio gap selftest``)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np


def json_safe(x: Any) -> Any:
    """``x`` with mappings as dicts of string keys, tuples and arrays as lists, numpy scalars as
    Python numbers, non-finite floats as ``None`` (JSON has no NaN), and any other non-JSON value
    as its ``str``."""
    if isinstance(x, Mapping):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, np.ndarray):
        return json_safe(x.tolist())
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if x is None or isinstance(x, (str, int, bool)):
        return x
    return str(x)
