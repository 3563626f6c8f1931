"""Helpers for the margin tests: the SDOF delay model, the closed form of plant-models.md
§5.2, the DDE's exact critical delay computed here independently of the code under test."""

from __future__ import annotations

import numpy as np
from rehearse_helpers import BENCH_STATION, IDEAL, REPO

SDOF = REPO / "examples" / "models" / "sdof-delay.toml"
M, C, K_N = 250.0, 10000.0, 250000.0  # the model file's numerical m, c, k_n (m, N, kg, s)
K_E = 1.0e6  # the ideal station's specimen, 1 kN/mm, in N/m
# a +-1 m full scale on the ideal station: a diverging test ends at 1 m, not 1e12 mm
FULL_SCALE = ['signals["DOF 1 Displacement"].min=-1000.0',
              'signals["DOF 1 Displacement"].max=1000.0']
CASE = [REPO / "examples" / "rths-benchmark" / f"case{i}.toml" for i in range(1, 5)]

__all__ = ["BENCH_STATION", "CASE", "FULL_SCALE", "IDEAL", "REPO", "SDOF", "closed_form"]


def closed_form(m: float, c: float, k_n: float, k_e: float) -> tuple[float, float]:
    """(tau_cr s, frequency Hz): (k_n - m w^2)^2 + (c w)^2 = k_e^2, a quadratic in w^2; then
    z = -(k_n - m w^2 + i c w) / k_e, tau = [(-arg z) mod 2 pi] / w, the smallest over the
    roots (plant-models.md §5.2)."""
    best = (np.inf, np.nan)
    for w2 in np.roots([m * m, c * c - 2 * k_n * m, k_n * k_n - k_e * k_e]):
        if abs(w2.imag) > 1e-9 * abs(w2) or w2.real <= 0:
            continue
        w = float(np.sqrt(w2.real))
        z = -(k_n - m * w * w + 1j * c * w) / k_e
        tau = float((-np.angle(z)) % (2 * np.pi) / w)
        best = min(best, (tau, w / (2 * np.pi)))
    return best
