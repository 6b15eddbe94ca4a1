"""Metrics and results as strict JSON (RFC 8259): a value that is not a finite number is null."""

import json
import math

import numpy as np


def _finite(value):
    """``value`` with every float that is NaN or infinite replaced by None, numpy scalars and
    arrays made plain Python, recursively through dicts, lists and tuples."""
    if isinstance(value, dict):
        return {str(k): _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    if isinstance(value, np.ndarray):
        return _finite(value.tolist())
    if isinstance(value, (np.bool_,)):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, (float, np.floating)):
        value = float(value)
        return value if math.isfinite(value) else None
    return value


def dumps(value, indent: int | None = 2) -> str:
    """``value`` as strict JSON: NaN and ±Infinity written as null (a strict parser rejects the
    bare NaN that Python's json writes by default)."""
    return json.dumps(_finite(value), indent=indent, allow_nan=False)
