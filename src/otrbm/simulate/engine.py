"""The monodomain time stepping for given conductivities: assembly, stability, the run loop.

Equation (dimensionless ``u``, ``t`` in ms, ``x`` in mm, ``D`` in mm²/ms)::

    du/dt = ∇·(D ∇u) + h u²(1 − u)/τ_in − u/τ_out + J_stim,   D ∇u · n = 0 on the boundary

Space: P1 stiffness and lumped mass (:mod:`otrbm.simulate.diffusion`), with the nodes renumbered inside
the engine by reverse Cuthill–McKee (:func:`otrbm.mesh.ordering.bandwidth_order`) so that the stiffness
product reads its vector from nearby memory; stimuli, snapshots, the observer and the activation map
stay in the mesh's numbering. Measured at 81 k nodes in gmsh's own numbering (2 cores): 1.0–1.1 → 0.64–0.71
ms per product, 1.36 → 0.96 ms per step of the benchmark's run. The product sums each row in the new column
order, so ``u`` differs from the mesh-order product's by rounding only (activation times by < 1e-13 ms).

Time: Godunov operator splitting with step ``dt``. Each step is a reaction
sub-step (:class:`~otrbm.simulate.ionic.MitchellSchaeffer`: forward Euler for u,
Rush–Larsen for h, plus ``dt·J_stim``), then a diffusion sub-step, explicit
(:class:`~otrbm.simulate.diffusion.ExplicitDiffusion`) or implicit
(:class:`~otrbm.simulate.diffusion.ImplicitDiffusion`); ``λ_max`` of the explicit
stability limit is estimated once, on first use.

With numba installed (``engine="auto"`` or ``"numba"``) a step is three compiled passes over the nodes, each
on numba's threads (:mod:`~otrbm.simulate.monodomain_kernel`: reaction; the stiffness product; the diffusion
update with the threshold crossings) instead of about twenty numpy passes, with the same arithmetic in the
same order: the same numbers to the last bit. Measured (``benchmarks/results/ep.json``, 150 ms at 81 k nodes,
2 cores): 0.75 ms per step against 1.83 ms for numpy, 6.6 s against 14.3 s in all (before the renumbering
and the parallel node passes: 1.36 ms per step, 11.2 s).

``scheme = "auto"`` uses explicit steps when ``dt`` is below 0.9× the limit,
explicit sub-steps (at most ``max_substeps`` per dt) when that suffices, and the
implicit step otherwise. The solution is checked every few steps: ``u`` outside
[−1, 2] or not finite raises :class:`SolverError` with ``dt`` and the limit.

:class:`MonodomainEngine` takes ``D_l``, ``D_t`` as the parameters give them (an unset
``D_l`` reads as its continuum value). :class:`otrbm.simulate.Monodomain` is the engine
with the conductivities calibrated to the mesh first; the calibration's plane waves
(:mod:`otrbm.simulate.calibrate`) run on the engine itself.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import SolverError
from ..fields.laplace import stiffness
from ..mesh.core import Mesh
from ..mesh.ordering import bandwidth_order, inverse, permute_symmetric
from .conductivity import conductivity_tensors
from .diffusion import ExplicitDiffusion, ImplicitDiffusion, largest_eigenvalue, lumped_mass
from .eikonal import resolve_engine
from .ionic import MitchellSchaeffer
from .model import EPModel, require_positive
from .params import EPParams
from .results import ActivationResult
from .snapshots import SnapshotWriter
from .stimulus import ResolvedStimulus, Stimulus

#: u outside this range means the run has blown up
U_RANGE = (-1.0, 2.0)
#: fraction of the explicit stability limit that ``auto`` uses
SAFETY = 0.9
CHECK_EVERY = 10  # steps between blow-up checks
#: ms without a new activation (after the last stimulus) after which a run to activation gives up
STALL_MS = 50.0


def load_monodomain_kernel():
    """:mod:`~otrbm.simulate.monodomain_kernel`, compiled (or loaded from numba's disk cache); None when numba
    does not import (the numpy path runs instead)."""
    try:
        from . import monodomain_kernel as kernel
    except ImportError:  # numba installed but broken (e.g. a NumPy it does not support)
        return None
    kernel.warm_up()
    return kernel


Progress = Callable[[float, float], None]  # (t, t_end or its current estimate) in ms
Observer = Callable[[float, np.ndarray], None]  # (t ms, u (N,) read-only, in the mesh's numbering)


@dataclass
class RunPlan:
    """What a run does, settled (and checked) before its first step."""

    t_end: float | None
    """ms; the requested end, None for a run to activation"""
    t_max: float
    horizon: float
    """ms; t_end, or t_max for a run to activation"""
    dt: float
    n_steps: int
    """steps to the horizon"""
    stims: list[ResolvedStimulus]
    stim_nodes: list[np.ndarray]
    """each stimulus's nodes in the simulation's numbering"""
    stim_end: float
    """ms; when the last stimulus is over"""
    scheme: str
    n_sub: int
    writer: SnapshotWriter | None
    every: float
    observe: Observer | None
    observe_every: float
    progress: Progress | None
    report_every: int
    """steps between progress calls"""

    @property
    def to_activation(self) -> bool:
        """True for a run until every node has activated (no t_end)."""
        return self.t_end is None


class RunState:
    """The solution ``(u, h)`` of a run in progress and its activation record."""

    def __init__(self, ionic: MitchellSchaeffer, n: int) -> None:
        self.u, self.h = ionic.rest_state(n)
        self.u_prev = np.empty(n)
        self.work = np.empty(n)
        self.activation = np.full(n, np.inf)
        self.waiting = np.ones(n, dtype=bool)
        self.n_waiting = n
        self.t_last = 0.0  # ms, latest activation so far
        self.t_all: float | None = None  # ms, when the last node activated
        self.next_snap = 0.0
        self.next_obs = 0.0


class MonodomainEngine(EPModel):
    """Assembled monodomain problem with the conductivities of ``params``; :meth:`run` simulates it.

    Parameters as for :class:`otrbm.simulate.Monodomain`, less the calibration: ``D_l``, ``D_t``
    are used as ``params`` gives them.
    """

    model = "monodomain"
    setup_timing = "assembly"

    def __init__(self, mesh: Mesh, fibers: np.ndarray, params: EPParams | None = None,
                 per_tet: bool | None = None, engine: str = "auto") -> None:
        #: the inner loop: "numba" (fused compiled passes, :mod:`~otrbm.simulate.monodomain_kernel`;
        #: the same numbers to the last bit) or "numpy"; "auto": numba when it is installed
        self.engine = resolve_engine(engine, "monodomain")
        super().__init__(mesh, fibers, params, per_tet)
        if self.conductivity.get("seconds"):
            self.timings["calibration"] = self.conductivity["seconds"]
        self._lambda: tuple[float, str] | None = None

    def _parameters(self, p: EPParams) -> EPParams:
        #: how D_l, D_t were chosen (see :func:`otrbm.simulate.calibrate.mesh_conductivities`)
        self.conductivity: dict = {"source": "explicit", "D_l": p.D_l, "D_t": p.D_t}
        return p

    def _assemble(self, f: np.ndarray) -> None:
        p, mesh = self.params, self.mesh
        K = stiffness(mesh.points, mesh.tets, conductivity_tensors(f, p.D_l, p.D_t))
        #: the simulation's node numbering (memory locality, see the module docstring): its node j is the
        #: mesh's node ``order[j]``; :attr:`K` and :attr:`mass` are in it
        self.order = bandwidth_order(K)
        self._rank = inverse(self.order)
        self.K = permute_symmetric(K, self.order)
        del K
        self.mass = lumped_mass(mesh.points, mesh.tets)[self.order]

    def _to_mesh(self, u: np.ndarray) -> np.ndarray:
        """Values per node of the simulation's numbering in the mesh's numbering (a new read-only array)."""
        out = u[self._rank]
        out.flags.writeable = False
        return out

    # ------------------------------------------------------------ stability
    @property
    def lambda_max(self) -> float:
        """Largest eigenvalue of ``M_L⁻¹ K`` (1/ms), computed on first use."""
        if self._lambda is None:
            t0 = time.perf_counter()
            self._lambda = largest_eigenvalue(self.K, self.mass)
            self.timings["stability"] = time.perf_counter() - t0
        return self._lambda[0]

    @property
    def dt_limit(self) -> float:
        """Explicit (forward Euler) diffusion stability limit ``2/λ_max`` in ms."""
        lam = self.lambda_max
        return 2.0 / lam if lam > 0 else math.inf

    @property
    def dt_limit_reaction(self) -> float:
        """Forward Euler limit of the ionic term, ``2/(1/τ_in + 1/τ_out)`` ms (its steepest decay for u ≤ 1)."""
        p = self.params
        return 2.0 / (1.0 / p.tau_in + 1.0 / p.tau_out)

    def choose_scheme(self, dt: float) -> tuple[str, int]:
        """``(scheme, substeps)`` for step ``dt``: what ``params.scheme`` resolves to here."""
        p = self.params
        if p.scheme == "implicit":
            return "implicit", 1
        if p.scheme == "explicit":
            return "explicit", 1
        n = max(1, math.ceil(dt / (SAFETY * self.dt_limit)))
        return ("explicit", n) if n <= p.max_substeps else ("implicit", 1)

    def _unstable(self, what: str, dt: float) -> str:
        return (
            f"{what}: dt = {dt:.4g} ms, explicit stability limit {self.dt_limit:.4g} ms "
            f"(2/λ_max of M_L⁻¹K, λ_max ≈ {self.lambda_max:.4g} 1/ms; reaction limit {self.dt_limit_reaction:.3g} ms). "
            "Fix: use dt below the limit, or scheme = 'implicit' / 'auto'"
        )

    # ------------------------------------------------------------------ run
    def run(
        self,
        stimuli: Stimulus | Sequence[Stimulus],
        t_end: float | None = None,
        snapshots: str | None = None,
        every: float = 1.0,
        progress: Progress | None = None,
        check_stability: bool = True,
        observe: Observer | None = None,
        observe_every: float = 1.0,
        t_max: float | None = None,
    ) -> ActivationResult:
        """Simulate from rest for ``t_end`` ms (default ``params.t_end``); return activation times.

        With no ``t_end`` (here or in the parameters) the run lasts until every node
        has activated plus ``params.t_margin`` ms, at most ``t_max`` ms (default
        ``params.t_max``; see the module docstring of :mod:`otrbm.simulate.monodomain`
        for the other stop).
        ``snapshots``: folder for a VTU time series of ``u`` every ``every`` ms
        (plus ``u.pvd``). ``progress(t, t_end)`` is called about 200 times (with no
        ``t_end``: about every ms, with an estimate of the end time that becomes exact
        once every node has activated, and a last time with ``t == t_end``).
        ``check_stability=False`` skips the up-front dt check of explicit runs
        (the blow-up detection stays on). ``observe(t, u)`` is called at t = 0 and then
        at the first step at or after every multiple of ``observe_every`` ms, with the
        dimensionless ``u`` (N,) in the mesh's node numbering, a read-only array of its own per call,
        e.g. to compute an ECG on the fly (:mod:`otrbm.simulate.ecg`).
        """
        plan = self._plan(stimuli, t_end, t_max, snapshots, every, progress, check_stability, observe,
                          observe_every)
        t0 = time.perf_counter()
        diffuse = self._diffusion(plan.scheme, plan.dt, plan.n_sub)
        ionic = MitchellSchaeffer(self.params, plan.dt)
        step, engine = self._stepper(plan, ionic, diffuse)
        setup = time.perf_counter() - t0
        state = self._start(plan, ionic)
        t_loop = time.perf_counter()
        stop, steps = self._time_loop(plan, state, step)
        loop = time.perf_counter() - t_loop
        info = self._info(plan, state, diffuse, stop, steps, setup, loop)
        return self._result(state.activation[self._rank], {**info, "engine": engine})

    def _plan(self, stimuli: Stimulus | Sequence[Stimulus], t_end: float | None, t_max: float | None,
              snapshots: str | None, every: float, progress: Progress | None, check_stability: bool,
              observe: Observer | None, observe_every: float) -> RunPlan:
        """Set-up and validation of a run: its end, steps, stimuli, scheme, outputs (see :meth:`run`)."""
        p = self.params
        t_end = p.t_end if t_end is None else float(t_end)
        to_activation = t_end is None
        t_max = p.t_max if t_max is None else float(t_max)
        horizon = t_max if to_activation else t_end
        require_positive("t_max" if to_activation else "t_end", horizon)
        dt = p.dt
        n_steps = max(1, math.ceil(horizon / dt - 1e-9))
        stims = self._stimuli(stimuli)
        scheme, n_sub = self.choose_scheme(dt)
        if check_stability and dt > self.dt_limit_reaction:
            raise SolverError(self._unstable("the ionic step is unstable", dt))
        if check_stability and scheme == "explicit" and dt / n_sub > self.dt_limit:
            raise SolverError(self._unstable("explicit diffusion would be unstable", dt / n_sub))
        stim_nodes = [self._rank[s.nodes] for s in stims]
        writer = SnapshotWriter(self.mesh, snapshots) if snapshots else None
        if writer is not None:
            require_positive("snapshot interval every", every)
        if observe is not None:
            require_positive("observation interval observe_every", observe_every)
        return RunPlan(
            t_end=t_end, t_max=t_max, horizon=horizon, dt=dt, n_steps=n_steps, stims=stims, stim_nodes=stim_nodes,
            stim_end=max(s.start + s.duration for s in stims), scheme=scheme, n_sub=n_sub, writer=writer,
            every=every, observe=observe, observe_every=observe_every, progress=progress,
            report_every=max(1, round(1.0 / dt)) if to_activation else max(1, n_steps // 200),
        )

    def _diffusion(self, scheme: str, dt: float, n_sub: int) -> ExplicitDiffusion | ImplicitDiffusion:
        """The in-place diffusion sub-step ``u ← u + dt ∇·(D∇u)`` of the chosen scheme."""
        if scheme == "explicit":
            return ExplicitDiffusion(self.K, self.mass, dt, n_sub)
        return ImplicitDiffusion(self.K, self.mass, dt, self.params.solver, self.params.tol)

    def _start(self, plan: RunPlan, ionic: MitchellSchaeffer) -> RunState:
        """The resting state, written to the snapshots and shown to the observer at t = 0."""
        st = RunState(ionic, self.mesh.n_points)
        if plan.writer is not None:
            plan.writer.write(0.0, self._to_mesh(st.u))
            st.next_snap = plan.every
        if plan.observe is not None:
            plan.observe(0.0, self._to_mesh(st.u))
            st.next_obs = plan.observe_every
        return st

    def _stepper(self, plan: RunPlan, ionic: MitchellSchaeffer, diffuse: ExplicitDiffusion | ImplicitDiffusion
                 ) -> tuple[Callable[[RunState, float, float], None], str]:
        """``(step, engine)``: ``step(st, t, t_new)`` advances ``st`` over ``[t, t_new)`` in place (reaction,
        stimuli, diffusion, threshold crossings), with the compiled passes when the engine is numba."""
        dt = plan.dt
        kernel = load_monodomain_kernel() if self.engine == "numba" else None
        if kernel is None:
            def step(st: RunState, t: float, t_new: float) -> None:
                np.copyto(st.u_prev, st.u)
                ionic.step(st.u, st.h, st.work)
                self._stimulate(st.u, plan, t, dt)
                diffuse(st.u)
                self._record_crossings(st, t, t_new, dt)
            return step, "numpy"
        coef, thr = ionic.coefficients, self.params.threshold
        explicit = isinstance(diffuse, ExplicitDiffusion)
        if explicit:  # unsigned views of the indices: numba then skips its negative-index wrap-around
            K = diffuse.K
            csr = (K.indptr.view(f"u{K.indptr.itemsize}"), K.indices.view(f"u{K.indices.itemsize}"), K.data)

        def fast(st: RunState, t: float, t_new: float) -> None:
            kernel.reaction(st.u, st.h, st.u_prev, *coef)
            self._stimulate(st.u, plan, t, dt)
            if not explicit:
                diffuse(st.u)
                self._record_crossings(st, t, t_new, dt)
                return
            for s in range(diffuse.n_sub):
                kernel.product(*csr, st.u, st.work)
                n = kernel.explicit_update(st.u, st.work, diffuse.scale, s == diffuse.n_sub - 1, st.u_prev,
                                           st.waiting, st.activation, thr, t, dt)
            if n:
                st.n_waiting -= n
                st.t_last = t_new
        return fast, "numba"

    def _time_loop(self, plan: RunPlan, st: RunState, step: Callable[[RunState, float, float], None]
                   ) -> tuple[str, int]:
        """Step to the horizon or to a stop rule; ``(info["stop"], steps taken)``."""
        dt, n_steps = plan.dt, plan.n_steps
        for k in range(n_steps):
            t = k * dt
            t_new = t + dt
            step(st, t, t_new)
            stop = self._stop_rule(plan, st, t_new) if plan.to_activation else None
            done = stop is not None
            if done or k % CHECK_EVERY == CHECK_EVERY - 1 or k == n_steps - 1:
                self._check_range(st.u, t_new, plan)
            self._outputs(plan, st, k, t_new, done)
            if done:
                return stop, k + 1
        return ("t_max" if plan.to_activation else "t_end"), n_steps

    @staticmethod
    def _stimulate(u: np.ndarray, plan: RunPlan, t: float, dt: float) -> None:
        """Add each stimulus's share of the step ``[t, t + dt)`` (it acts over ``[start, start + duration)``)."""
        for s, nodes in zip(plan.stims, plan.stim_nodes):
            overlap = min(t + dt, s.start + s.duration) - max(t, s.start)
            if overlap > 0:
                u[nodes] += overlap * s.amplitude

    def _record_crossings(self, st: RunState, t: float, t_new: float, dt: float) -> None:
        """Activation times of the nodes that crossed the threshold in this step (interpolated inside it)."""
        thr = self.params.threshold
        crossed = st.u >= thr
        crossed &= st.waiting
        idx = np.flatnonzero(crossed)
        if len(idx):
            a, b = st.u_prev[idx], st.u[idx]
            frac = np.clip((thr - a) / np.where(b > a, b - a, 1.0), 0.0, 1.0)
            st.activation[idx] = t + frac * dt
            st.waiting[idx] = False
            st.n_waiting -= len(idx)
            st.t_last = t_new

    def _stop_rule(self, plan: RunPlan, st: RunState, t_new: float) -> str | None:
        """Why a run to activation ends at ``t_new`` ("all activated", "stalled"), or None to go on."""
        if st.n_waiting == 0:
            st.t_all = t_new if st.t_all is None else st.t_all
            if t_new >= st.t_all + self.params.t_margin - 1e-9:
                return "all activated"
        elif t_new >= plan.stim_end and t_new - max(st.t_last, plan.stim_end) >= STALL_MS - 1e-9:
            return "stalled"
        return None

    def _check_range(self, u: np.ndarray, t_new: float, plan: RunPlan) -> None:
        """Raise :class:`SolverError` when ``u`` has left :data:`U_RANGE` (or is not finite)."""
        lo, hi = float(u.min()), float(u.max())
        if not (U_RANGE[0] <= lo and hi <= U_RANGE[1]):
            raise SolverError(self._unstable(
                f"the monodomain solution blew up by t = {t_new:.3f} ms (u in [{lo:.3g}, {hi:.3g}], "
                f"scheme {plan.scheme}, {plan.n_sub} sub-step(s))", plan.dt / plan.n_sub))

    def _outputs(self, plan: RunPlan, st: RunState, k: int, t_new: float, done: bool) -> None:
        """Snapshots, observer and progress after step ``k``."""
        if plan.writer is not None and t_new >= st.next_snap - 1e-9:
            plan.writer.write(t_new, self._to_mesh(st.u))
            st.next_snap = (math.floor(t_new / plan.every + 1e-9) + 1) * plan.every
        if plan.observe is not None and t_new >= st.next_obs - 1e-9:
            plan.observe(t_new, self._to_mesh(st.u))
            st.next_obs = (math.floor(t_new / plan.observe_every + 1e-9) + 1) * plan.observe_every
        if plan.progress is not None and (k % plan.report_every == 0 or k == plan.n_steps - 1 or done):
            if done or k == plan.n_steps - 1:
                plan.progress(t_new, t_new)
            elif not plan.to_activation:
                plan.progress(t_new, plan.t_end)
            else:
                frac = 1.0 - st.n_waiting / self.mesh.n_points
                plan.progress(t_new, self._end_estimate(t_new, st.t_all, frac, plan.horizon))

    def _end_estimate(self, t: float, t_all: float | None, frac: float, horizon: float) -> float:
        """ms; expected end of a run to activation (the activated volume grows roughly like t²)."""
        if t_all is not None:
            return min(t_all + self.params.t_margin, horizon)
        if frac <= 0:
            return horizon
        return min(max(t / math.sqrt(frac), t), horizon)

    def _info(self, plan: RunPlan, st: RunState, diffuse: ExplicitDiffusion | ImplicitDiffusion, stop: str,
              steps: int, setup: float, loop: float) -> dict:
        """The run information (``ActivationResult.info``; the summary fields are added by the result)."""
        p = self.params
        return {
            "scheme": plan.scheme,
            "substeps": plan.n_sub,
            "dt_ms": plan.dt,
            "dt_limit_ms": self.dt_limit,
            "lambda_max_per_ms": self.lambda_max,
            "lambda_method": self._lambda[1] if self._lambda else None,
            "steps": steps,
            "t_end_ms": steps * plan.dt,
            "requested_t_end_ms": plan.t_end,
            "t_max_ms": plan.t_max if plan.to_activation else None,
            "stop": stop,
            "all_activated_at_ms": st.t_all,
            "D_l": p.D_l,
            "D_t": p.D_t,
            "conductivity": self.conductivity,
            **self._run_info(plan.stims, solver_setup=setup, time_loop=loop),
            "linear_iterations": diffuse.iterations,
            "linear_solver": diffuse.method,
            "snapshots": str(plan.writer.index_path) if plan.writer else None,
        }
