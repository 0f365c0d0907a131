"""Strict JSON for every ``--json`` writer: NaN and infinities become ``null``.

Python's ``json.dumps`` writes bare ``NaN`` and ``Infinity``, which no strict parser (and no
other language's) accepts; an unset score is ``null``. Floats inside NumPy scalars and arrays,
tuples and sets are converted on the way.
"""
from __future__ import annotations

import json
import math
from typing import Any


def _clean(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, (str, int, bool)) or obj is None:
        return obj
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, (set, frozenset)):
        return [_clean(v) for v in sorted(obj, key=repr)]
    tolist = getattr(obj, "tolist", None)  # NumPy scalars and arrays, without importing NumPy
    if callable(tolist):
        return _clean(tolist())
    return obj


def dumps(obj: Any, **kw: Any) -> str:
    """``json.dumps`` that never writes NaN or Infinity (they become ``null``); ``allow_nan`` is
    off, so anything that still slips through raises instead of writing invalid JSON."""
    kw.setdefault("allow_nan", False)
    return json.dumps(_clean(obj), **kw)
