"""Mitchell–Schaeffer (2003) two-variable ionic model, vectorised over nodes.

    du/dt = h u² (1 − u) / τ_in − u / τ_out + J_stim           (+ diffusion, see monodomain)
    dh/dt = (1 − h) / τ_open   if u < v_gate
            −h / τ_close       otherwise

``u`` is the dimensionless transmembrane potential (0 rest, ≈1 plateau) and
``h`` the inactivation gate (1 at rest). Times in ms, ``J_stim`` in 1/ms.
The mV view used for output is ``V = V_REST + V_SPAN · u = −80 + 100 u`` mV
(a display convention; the model itself is dimensionless).

Time stepping (one reaction sub-step of the operator splitting):
``u`` by forward Euler, ``h`` by the Rush–Larsen update, which is exact for
the gate equation at frozen ``u``: ``h ← h∞ + (h − h∞) exp(−dt/τ)``.
"""

from __future__ import annotations

import math

import numpy as np

from .params import EPParams

V_REST = -80.0  # mV at u = 0
V_SPAN = 100.0  # mV per unit u


def to_mV(u: np.ndarray) -> np.ndarray:  # noqa: N802 (unit name)
    """Membrane potential in mV of dimensionless ``u`` (``−80 + 100 u``)."""
    return V_REST + V_SPAN * np.asarray(u)


def from_mV(v: np.ndarray) -> np.ndarray:  # noqa: N802 (unit name)
    """Dimensionless ``u`` of a potential in mV."""
    return (np.asarray(v) - V_REST) / V_SPAN


def ionic_current(u: np.ndarray, h: np.ndarray, p: EPParams) -> np.ndarray:
    """Reaction term ``h u²(1 − u)/τ_in − u/τ_out`` (1/ms)."""
    return h * u * u * (1.0 - u) / p.tau_in - u / p.tau_out


class MitchellSchaeffer:
    """Reaction sub-step of length ``dt`` (ms) for arrays of nodes; works in place.

    The exponential factors of the gate update are computed once per ``dt``.
    """

    def __init__(self, p: EPParams, dt: float) -> None:
        self.p = p
        self.dt = dt
        self._open = math.exp(-dt / p.tau_open)
        self._close = math.exp(-dt / p.tau_close)
        self._a = dt / p.tau_in
        self._b = 1.0 - dt / p.tau_out

    @property
    def coefficients(self) -> tuple[float, float, float, float, float]:
        """``(dt/τ_in, 1 − dt/τ_out, v_gate, e^{−dt/τ_open}, e^{−dt/τ_close})``: the step's constants."""
        return self._a, self._b, self.p.v_gate, self._open, self._close

    @staticmethod
    def rest_state(n: int) -> tuple[np.ndarray, np.ndarray]:
        """``(u, h)`` at rest: u = 0, h = 1."""
        return np.zeros(n), np.ones(n)

    def step(self, u: np.ndarray, h: np.ndarray, work: np.ndarray) -> None:
        """Advance ``u`` and ``h`` by ``dt`` in place (``work``: scratch array like ``u``).

        Forward Euler ``u ← u + dt (h u²(1−u)/τ_in − u/τ_out)`` using the gate at
        the start of the step, then Rush–Larsen for ``h`` with the new ``u``.
        """
        # work = dt/τ_in · h u² (1 − u)
        np.multiply(u, u, out=work)
        work *= h
        work *= 1.0 - u
        work *= self._a
        u *= self._b
        u += work
        below = u < self.p.v_gate
        # h ← 1 − (1 − h) e^{−dt/τ_open} below the gate, h e^{−dt/τ_close} above
        np.multiply(h, np.where(below, self._open, self._close), out=h)
        h += np.where(below, 1.0 - self._open, 0.0)
