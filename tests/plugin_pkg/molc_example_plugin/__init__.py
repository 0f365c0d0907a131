"""A third-party atom type for molc, advertised through the ``molc.atoms`` entry-point group."""
from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from molc.stdlib_atoms.contract import AtomType, ParamKind, ParamSpec, PortSpec


class ClippedGain(AtomType):
    """y = clip(gain * x, -limit, limit): a saturating amplifier (a plug-in example)."""

    name = "clipped_gain"
    params = (ParamSpec("gain", ParamKind.FLOAT, 2.0, -10.0, 10.0),
              ParamSpec("limit", ParamKind.FLOAT, 1.0, 0.0, 100.0))
    inputs = (PortSpec("x", None),)
    outputs = (PortSpec("value", None),)
    summary = "saturating amplifier (example plug-in)"

    def step(self, inputs: Mapping[str, Any], t: float) -> Mapping[str, Any]:
        x = np.nan_to_num(np.asarray(inputs.get("x", 0.0), dtype=float), posinf=0.0, neginf=0.0)
        lim = float(self.p["limit"])
        y = np.clip(float(self.p["gain"]) * x, -lim, lim)
        return {"value": float(y) if y.ndim == 0 else y}
