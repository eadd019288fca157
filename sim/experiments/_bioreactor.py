"""Section 3.1 of the paper: the chaotic bioreactor under first-order SDS control.

Three experiments, all through :func:`sim.simulate` (explicit Euler, dt = 0.01 s):

* **Fig. 4, open loop.** Constant controls ``(u, feed) = (0.8012, 0.0004)`` and
  ``(1.0652, 0.0004)`` from a 1e-4 neighbourhood of the equilibrium they hold: a stable focus
  and an unstable one surrounded by a limit cycle. Between the two lies the Hopf bifurcation
  at ``u ≈ 0.829`` (:func:`hopf_control` finds it from the analytic Jacobian).
* **Fig. 5, tracking error** ``e_i = 100 (c_i − c_i*)/c_i*`` over two phases of 50 s, for
  three cases: the ideal Φ̂; Φ̂ with ``γ̂ = 1.1 γ`` and SDS feedback (Λ = 1); the same wrong
  Φ̂ with the feed-forward part only.
* **Fig. 6, controls** against the ideal equilibrium controls of the set points.

Protocol details that the paper leaves open, and the choices made here (see
:class:`BioreactorProtocol`):

* The start is the steady state ``c = (0.1237, 0.8760)``; the paper prints ``(0.0737,
  0.8760)``, which is not an equilibrium of Eq. 9 (REFERENCE §2, erratum).
* The integrator starts at ``w = 0`` in every case: the controller has to build up the whole
  compensation of the wrong model itself.
* The measured ``ċ`` is the finite difference of the last two samples over the 0.5 s hold
  (``sensor="finite_difference"``): the only thing a sampled controller without a model of the
  plant can know, and the *average* derivative that the held control produced over the hold,
  which is what the integrator has to balance (integrating ``Δc`` instead of differentiating:
  the Section 5 remark). The idealised ``"exact"`` sensor — the instantaneous ``ċ`` at the
  tick — works for holds of 0.1 s or less, but with the paper's 0.5 s hold the sampled loop
  around the unstable focus does not settle (errors of 10–20 % at the ends of the phases).
  At the start of a phase there is no past sample and the measurement is 0, which is right
  there because the plant is at (or, after phase 1, within 1e-6 of) rest.
* Phase 2 continues phase 1: the same state, and the integrator ``w`` carried over.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import brentq

import sim

__all__ = [
    "BIOREACTOR_CASES",
    "BioreactorCaseRun",
    "BioreactorExperiment",
    "BioreactorProtocol",
    "HopfScan",
    "OpenLoopRun",
    "bioreactor_open_loop",
    "hopf_control",
    "hopf_scan",
    "open_loop_eigenvalues",
    "run_bioreactor_case",
    "run_bioreactor_experiment",
]

#: case name -> (γ̂/γ of the model, SDS dynamic feedback on?)
BIOREACTOR_CASES = {
    "ideal": (1.0, True),
    "imperfect_feedback": (1.1, True),
    "imperfect_no_feedback": (1.1, False),
}


@dataclass(frozen=True)
class BioreactorProtocol:
    """The numbers of the Section 3.1 protocol (paper values by default).

    Parameters
    ----------
    step : float
        Euler step dt in s (0.01).
    control_period : float
        Zero-order hold of the control in s (0.5).
    phase_duration : float
        Length of each of the two phases in s (50).
    speed_gain : float
        λ of the speed field ``v(c) = λ (c* − c)`` in 1/s (0.3, so ``e^{−λ·10/3} = 1/e``).
    feedback_gain : float
        Λ of the SDS integrator (1).
    model_gamma_factor : float
        ``γ̂/γ`` of the imperfect model (1.1).
    start : tuple of 2 floats
        Initial steady state ``c(0)``.
    targets : tuple of two (c1*, c2*)
        Set points of phase 1 and phase 2.
    feed : float
        Substrate feed flow of the open-loop runs (0.0004).
    open_loop_controls : tuple of two (u, feed)
        The constant controls of Fig. 4.
    open_loop_duration : float
        Length of the open-loop runs in s.
    open_loop_offset : float
        Size of the initial displacement from the equilibrium (1e-4).
    sensor : str
        How ċ is measured (see :mod:`sim._sensors`).
    params : BioreactorParams
        The true plant (β = 0.02, γ = 0.48, S = 1).
    """

    step: float = 0.01
    control_period: float = 0.5
    phase_duration: float = 50.0
    speed_gain: float = 0.3
    feedback_gain: float = 1.0
    model_gamma_factor: float = 1.1
    start: tuple = (0.1237, 0.8760)
    targets: tuple = ((0.1287, 0.8688), (0.1737, 0.7978))
    feed: float = 0.0004
    open_loop_controls: tuple = ((0.8012, 0.0004), (1.0652, 0.0004))
    open_loop_duration: float = 200.0
    open_loop_offset: float = 1e-4
    sensor: str = "finite_difference"
    params: sim.BioreactorParams = field(default_factory=sim.BioreactorParams)

    @classmethod
    def quick(cls) -> BioreactorProtocol:
        """The CI version: the same two 50 s phases, open loop for 120 s instead of 200 s.

        The closed loop is not shortened: in phase 2 the SDS loop with the lagging
        finite-difference ċ settles at ~0.15 1/s (not the speed field's 0.3), so the 0.1 %
        claim needs most of the 50 s, and the compiled loop runs them in milliseconds. 120 s is
        ~20 time constants of the limit cycle's growth (Re λ ≈ 0.16 1/s) and 3 of the stable
        focus's decay (Re λ ≈ −0.027 1/s).
        """
        return cls(open_loop_duration=120.0)

    def replace(self, **changes) -> BioreactorProtocol:
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict:
        out = dataclasses.asdict(self)
        out["params"] = dataclasses.asdict(self.params)
        out["start"] = list(self.start)
        out["targets"] = [list(t) for t in self.targets]
        out["open_loop_controls"] = [list(c) for c in self.open_loop_controls]
        return out


# ---------------------------------------------------------------------------------------
# open loop and the Hopf bifurcation


def open_loop_eigenvalues(u: float, feed: float = 0.0004,
                          params: sim.BioreactorParams | None = None) -> np.ndarray:
    """Eigenvalues of the Jacobian of Eq. 9 at the equilibrium held by ``(u, feed)``.

    Returns
    -------
    ndarray of shape (2,), complex
    """
    params = sim.BioreactorParams() if params is None else params
    c = sim.bioreactor_equilibrium([u, feed], params)
    return np.linalg.eigvals(sim.bioreactor_jacobian(c, [u, feed], params))


def hopf_control(feed: float = 0.0004, params: sim.BioreactorParams | None = None,
                 bracket: tuple = (0.75, 1.0), step: float | None = None) -> float:
    """The flow rate ``u`` of the Hopf bifurcation: where the focus changes stability.

    Without ``step``: where the largest real part of :func:`open_loop_eigenvalues` crosses
    zero (the ODE's bifurcation, the paper's u = 0.829). With ``step = h``: where the explicit
    Euler map ``c ← c + h ċ`` changes stability, ``max |1 + h λ| = 1``. Euler amplifies an
    oscillation by ``|1 + h λ| ≈ 1 + h (Re λ + h |λ|²/2)`` per step, so with h = 0.01 and
    ``|λ| ≈ 1.75`` the simulated bifurcation moves down to ``Re λ ≈ −0.015``, u ≈ 0.81.
    Brent's method on the analytic Jacobian, to 1e-12.
    """
    params = sim.BioreactorParams() if params is None else params

    def growth(u):
        eigenvalues = open_loop_eigenvalues(u, feed, params)
        if step is None:
            return float(np.max(eigenvalues.real))
        return float(np.max(np.abs(1.0 + step * eigenvalues)) - 1.0)

    lo, hi = bracket
    if not growth(lo) < 0.0 < growth(hi):
        raise ValueError(f"bracket {bracket} does not contain a change of stability")
    return float(brentq(growth, lo, hi, xtol=1e-12))


@dataclass
class OpenLoopRun:
    """One open-loop run of Fig. 4.

    Attributes
    ----------
    control : ndarray of shape (2,)
        The constant ``(u, feed)``.
    equilibrium : ndarray of shape (2,)
        The equilibrium it holds.
    eigenvalues : ndarray of shape (2,), complex
        Of the Jacobian there.
    result : SimulationResult
    initial_amplitude, final_amplitude : float
        The largest ``‖c − c_eq‖`` over the first and over the last revolution
        (``2π/|Im λ|``). Taking the maximum over a revolution makes the measure independent
        of where on its (very elongated) ellipse the orbit happens to be.
    """

    control: np.ndarray
    equilibrium: np.ndarray
    eigenvalues: np.ndarray
    result: sim.SimulationResult
    initial_amplitude: float
    final_amplitude: float

    @property
    def growth(self) -> float:
        """``final_amplitude / initial_amplitude``: < 1 for a stable focus, ≫ 1 near a cycle."""
        return self.final_amplitude / self.initial_amplitude

    @property
    def period(self) -> float:
        """``2π/|Im λ|`` of the linearisation, s."""
        return float(2.0 * np.pi / np.max(np.abs(self.eigenvalues.imag)))

    def summary(self) -> dict:
        return {
            "control": self.control.tolist(),
            "equilibrium": self.equilibrium.tolist(),
            "eigenvalues_real": self.eigenvalues.real.tolist(),
            "eigenvalues_imag": self.eigenvalues.imag.tolist(),
            "initial_amplitude": self.initial_amplitude,
            "final_amplitude": self.final_amplitude,
            "growth": self.growth,
            "duration": float(self.result.t_final),
            "status": self.result.status,
        }


def bioreactor_open_loop(control, protocol: BioreactorProtocol | None = None,
                         duration: float | None = None,
                         integrator: str = "euler") -> OpenLoopRun:
    """Run Eq. 9 at a constant control from ``c_eq + offset (1, 1)/√2``.

    Parameters
    ----------
    control : array_like of shape (2,)
        ``(u, feed)``; the equilibrium it holds must be a focus (complex eigenvalues).
    protocol : BioreactorProtocol, optional
    duration : float, optional
        Default ``protocol.open_loop_duration``; at least two revolutions.
    integrator : {"euler", "rk4"}
        Euler as in the paper (Fig. 4); RK4 to see the ODE's own bifurcation (the Euler
        step moves it, see :func:`hopf_control`).
    """
    protocol = BioreactorProtocol() if protocol is None else protocol
    control = np.asarray(control, dtype=float)
    duration = protocol.open_loop_duration if duration is None else float(duration)
    equilibrium = sim.bioreactor_equilibrium(control, protocol.params)
    eigenvalues = np.linalg.eigvals(sim.bioreactor_jacobian(equilibrium, control,
                                                            protocol.params))
    if np.max(np.abs(eigenvalues.imag)) == 0.0:
        raise ValueError(f"control {control.tolist()} holds a node, not a focus")
    period = 2.0 * np.pi / np.max(np.abs(eigenvalues.imag))
    if duration < 2.0 * period:
        raise ValueError(f"duration must cover two revolutions ({2 * period:.3g} s), "
                         f"got {duration}")
    start = equilibrium + protocol.open_loop_offset * np.array([1.0, 1.0]) / np.sqrt(2.0)
    result = sim.simulate(sim.Bioreactor(protocol.params), sim.ConstantControl(control),
                          start, duration, step=protocol.step,
                          control_period=protocol.control_period, integrator=integrator,
                          record_every=5)
    distance = np.linalg.norm(result.state - equilibrium, axis=1)
    first = result.t <= period
    last = result.t >= result.t[-1] - period
    return OpenLoopRun(control, equilibrium, eigenvalues, result,
                       float(distance[first].max()), float(distance[last].max()))


@dataclass
class HopfScan:
    """Limit-cycle amplitude against the flow rate u (RK4, from a 1e-4 neighbourhood).

    A supercritical Hopf bifurcation has a cycle of amplitude ∝ √(u − u_H) just above u_H:
    ``amplitude²`` is linear in u and vanishes at u_H; :attr:`fitted_hopf_u` is the root of
    the least-squares line through the points above the bifurcation.
    """

    controls: np.ndarray
    amplitudes: np.ndarray
    fitted_hopf_u: float

    def summary(self) -> dict:
        return {"u": self.controls.tolist(), "amplitude": self.amplitudes.tolist(),
                "fitted_hopf_u": self.fitted_hopf_u, "integrator": "rk4"}


def hopf_scan(controls=(0.82, 0.84, 0.845, 0.85, 0.855, 0.86), feed: float = 0.0004,
              protocol: BioreactorProtocol | None = None, duration: float = 1000.0
              ) -> HopfScan:
    """Settle the open loop (RK4) at each ``u`` and measure the cycle's amplitude.

    ``duration`` must let the slowest growth (Re λ ≈ +0.010 1/s at u = 0.84) carry the orbit
    from 1e-4 to the cycle (~5 e-foldings, ~500 s) and then settle: 1000 s.
    """
    protocol = BioreactorProtocol() if protocol is None else protocol
    controls = np.asarray(controls, dtype=float)
    amplitudes = np.array([
        bioreactor_open_loop([u, feed], protocol, duration, integrator="rk4").final_amplitude
        for u in controls])
    u_hopf = hopf_control(feed, protocol.params)
    above = controls > u_hopf
    fitted = np.nan
    if above.sum() >= 2:
        slope, intercept = np.polyfit(controls[above], amplitudes[above] ** 2, 1)
        fitted = -intercept / slope
    return HopfScan(controls, amplitudes, float(fitted))


# ---------------------------------------------------------------------------------------
# closed loop, two phases


@dataclass
class BioreactorCaseRun:
    """One closed-loop case of Figs. 5 and 6 (both phases joined).

    Attributes
    ----------
    name : str
    t : ndarray of shape (n,)
    state : ndarray of shape (n, 2)
    control : ndarray of shape (n, 2)
    set_point : ndarray of shape (n, 2)
        ``c*`` in force at each record.
    equilibrium_control : ndarray of shape (n_phases, 2)
        The ideal control ``Φ(c*, 0)`` of each set point (the true plant).
    phase_end : ndarray of shape (n_phases,)
        End time of each phase.
    results : list of SimulationResult
        One per phase.
    """

    name: str
    t: np.ndarray
    state: np.ndarray
    control: np.ndarray
    set_point: np.ndarray
    equilibrium_control: np.ndarray
    phase_end: np.ndarray
    results: list

    @property
    def error_percent(self) -> np.ndarray:
        """``e_i = 100 (c_i − c_i*)/c_i*``, ndarray of shape (n, 2)."""
        return 100.0 * (self.state - self.set_point) / self.set_point

    @property
    def _phase_index(self) -> np.ndarray:
        return np.concatenate([np.full(r.t.shape[0], k) for k, r in enumerate(self.results)])

    @property
    def status(self) -> str:
        statuses = [r.status for r in self.results]
        return "diverged" if "diverged" in statuses else statuses[-1]

    def final_error_percent(self) -> list:
        """Per phase, ``[e1, e2]`` at the end of the phase."""
        e = self.error_percent
        index = self._phase_index
        return [e[index == k][-1].tolist() for k in range(len(self.results))]

    def max_abs_error_percent(self, last: float | None = None) -> list:
        """Per phase, ``max |e_i|`` over the phase (or over its last ``last`` seconds)."""
        e = self.error_percent
        index = self._phase_index
        out = []
        for k in range(len(self.results)):
            mask = index == k
            if last is not None:
                mask &= self.t >= self.phase_end[k] - last
            out.append(np.abs(e[mask]).max(axis=0).tolist())
        return out

    def summary(self) -> dict:
        index = self._phase_index
        return {
            "final_error_percent": self.final_error_percent(),
            "max_abs_error_percent": self.max_abs_error_percent(),
            "max_abs_error_percent_last_10s": self.max_abs_error_percent(last=10.0),
            "final_control": [self.control[index == k][-1].tolist()
                              for k in range(len(self.results))],
            "equilibrium_control": self.equilibrium_control.tolist(),
            "final_state": [self.state[index == k][-1].tolist()
                            for k in range(len(self.results))],
            "status": self.status,
        }


def _case_controller(name: str, protocol: BioreactorProtocol, target, initial_integrator):
    gamma_factor, feedback = BIOREACTOR_CASES[name]
    model = sim.BioreactorPhiHat(
        protocol.params.replace(gamma=protocol.params.gamma * gamma_factor))
    field_ = sim.LinearSpeedField(target, protocol.speed_gain)
    if feedback:
        return sim.FirstOrderSDS(model, field_, protocol.feedback_gain,
                                 initial_integrator=initial_integrator)
    return sim.FeedForwardOnly(model, field_)


def run_bioreactor_case(name: str, protocol: BioreactorProtocol | None = None
                        ) -> BioreactorCaseRun:
    """Run one case of :data:`BIOREACTOR_CASES` through both phases.

    Parameters
    ----------
    name : {"ideal", "imperfect_feedback", "imperfect_no_feedback"}
    protocol : BioreactorProtocol, optional
    """
    if name not in BIOREACTOR_CASES:
        raise ValueError(f"name must be one of {sorted(BIOREACTOR_CASES)}, got {name!r}")
    protocol = BioreactorProtocol() if protocol is None else protocol
    plant = sim.Bioreactor(protocol.params)
    state = np.asarray(protocol.start, dtype=float)
    integrator = None
    results, pieces = [], []
    offset = 0.0
    for target in protocol.targets:
        target = np.asarray(target, dtype=float)
        controller = _case_controller(name, protocol, target, integrator)
        # either engine leaves the controller's integrator where the run ended; phase 2
        # continues from it
        result = sim.simulate(plant, controller, state, protocol.phase_duration,
                              step=protocol.step, control_period=protocol.control_period,
                              sensor=protocol.sensor)
        results.append(result)
        pieces.append((result.t + offset, result.state, result.control,
                       np.broadcast_to(target, result.state.shape)))
        offset += result.t_final
        state = result.state[-1]
        # carry the integrator over: the controller's w after its last update is the one
        # it would use at the next tick
        integrator = controller.w.copy() if np.any(controller.w) else None
        if result.status == "diverged":
            break
    equilibrium_control = np.array([
        sim.bioreactor_equilibrium_control(np.asarray(tg, float), protocol.params)
        for tg in protocol.targets[:len(results)]])
    return BioreactorCaseRun(
        name=name,
        t=np.concatenate([p[0] for p in pieces]),
        state=np.concatenate([p[1] for p in pieces]),
        control=np.concatenate([p[2] for p in pieces]),
        set_point=np.concatenate([p[3] for p in pieces]),
        equilibrium_control=equilibrium_control,
        phase_end=np.cumsum([r.t_final for r in results]),
        results=results,
    )


@dataclass
class BioreactorExperiment:
    """Everything of Section 3.1: the open-loop runs, the Hopf point, the three cases."""

    protocol: BioreactorProtocol
    hopf_u: float
    euler_hopf_u: float
    scan: HopfScan
    open_loop: list
    cases: dict

    def to_json(self) -> dict:
        """The JSON of ``pda-net reproduce bioreactor --json``."""
        return {
            "protocol": self.protocol.as_dict(),
            "hopf": {
                "u": self.hopf_u,
                "euler_map_u": self.euler_hopf_u,
                "feed": self.protocol.feed,
                "paper_u": 0.829,
                "cycle_amplitudes": self.scan.summary(),
                "open_loop": [run.summary() for run in self.open_loop],
            },
            "cases": {name: case.summary() for name, case in self.cases.items()},
        }


def run_bioreactor_experiment(quick: bool = False,
                              protocol: BioreactorProtocol | None = None
                              ) -> BioreactorExperiment:
    """Run every experiment of Section 3.1 (``quick``: :meth:`BioreactorProtocol.quick`)."""
    if protocol is None:
        protocol = BioreactorProtocol.quick() if quick else BioreactorProtocol()
    open_loop = [bioreactor_open_loop(c, protocol) for c in protocol.open_loop_controls]
    scan = hopf_scan(feed=protocol.feed, protocol=protocol,
                     duration=1000.0)
    cases = {name: run_bioreactor_case(name, protocol) for name in BIOREACTOR_CASES}
    return BioreactorExperiment(
        protocol, hopf_control(protocol.feed, protocol.params),
        hopf_control(protocol.feed, protocol.params, step=protocol.step), scan, open_loop,
        cases)
