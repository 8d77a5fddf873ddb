"""Strict JSON (RFC 8259) for machine output: no NaN, no Infinity.

A float that is not finite becomes null; numpy scalars become Python numbers. Whoever makes
a value undefined says why beside it (a "..._reason" key), this only guarantees the format.
"""
import json
import math
from typing import Any


def clean(obj: Any) -> Any:
    """A copy of obj that json can write strictly."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [clean(v) for v in obj]
    if obj is None or isinstance(obj, (str, bool, int)):
        return obj
    if hasattr(obj, "item"):              # numpy scalar
        return clean(obj.item())
    if hasattr(obj, "tolist"):            # numpy array
        return clean(obj.tolist())
    return str(obj)


def dumps(obj: Any, **kwargs: Any) -> str:
    return json.dumps(clean(obj), allow_nan=False, **kwargs)
