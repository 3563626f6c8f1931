"""Identification of a rig's loop (command → displacement) as a discrete filter plus a delay.

What `vcontroller identify` does, as a library (docs/identification.md): read runs (station
recordings or text exports of a real controller), clean them (trip, dropouts, uneven stamps,
clipping), estimate the FRF (Welch H1 with coherence, or sine dwells), fit
``H(e^{jωΔt}) = e^{−jω·delay}·num(e^{−jωΔt})/den(e^{−jωΔt})`` with the order chosen by BIC,
and validate on held-out data.  numpy only (no scipy), so the command starts fast.
"""

from __future__ import annotations

from vcontroller.ident.data import IdentError, Run, load_run
from vcontroller.ident.study import Identification, identify

__all__ = ["IdentError", "Identification", "Run", "identify", "load_run"]
