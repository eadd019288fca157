"""Section 3.2 of the paper: the 3-joint arm under SDS and under computed torque (Figs. 7, 8).

Eight runs per set of gains — {SDS, computed torque} × {nominal, perturbed arm} × {control
period 0.01 s, 0.05 s} — on the physically consistent Lagrangian arm (:mod:`sim._arm`),
explicit Euler at dt = 0.01 s, from θ(0) = (0.0332, 0.0125, 1.0529), θ̇(0) = 0 to
θd = (0.1044, 1.1156, 0.6828). Both controllers use the *nominal* model Ψ̂0 = M̂θ̈ + Ĝ, so on
the perturbed arm (M1 = M2 = 20 kg, J = 0.75, k = 30) the model is wrong by a factor of ~2.

Protocol choices (the paper leaves them open):

* **Stop and horizon.** The paper halts a run when ``Σ|θ − θd| + Σ|θ̇| < 0.05``. Here every
  run continues to a fixed horizon of 20 s; ``time_to_reach`` is the first time the paper's
  criterion holds (``None``: never within the horizon) and ``final_theta``/``final_error``
  are taken at the horizon, so the final-error claims are about where the controller
  settles, not about where the stop criterion happened to cut it (``error_at_reach`` is the
  error at that moment).
* **Measured θ̈.** The finite difference of the sampled velocity over the control period,
  ``(θ̇_k − θ̇_{k−1})/T`` (``sensor="finite_difference"``): it lags, but needs no model. Since
  the integrator increment is ``Λ T M̂(a − θ̈_fd) = Λ M̂ (T a − Δθ̇)`` this is the paper's
  Section 5 remark: integrating before differencing, the controller never divides by T.
* **Integrator.** ``w(0) = 0``: the controller starts without any gravity compensation.

Gains (``GAINS``):

* ``"paper"``: SDS λf = Λ = 0.3, λp = 8, kv = 1; computed torque kp = λp = 8, kv = 1 and
  λf = 0.3 (the paper only says "λf < 1" for computed torque; 0.3 is the one value of λf it
  prints). These were tuned on the paper's printed model, whose gravity terms have the
  opposite sign (REFERENCE §3) — there the raised arm is a *stable* equilibrium. On the
  consistent arm gravity is destabilising about θd: its stiffness ``−∂G/∂θ`` is about
  −(M1+M2) L1 g sin θ2 ≈ −100 N m/rad at joint 2 (−210 on the perturbed arm), against which
  λf λp M̂22 ≈ 17 N m/rad of SDS stiffness and Λ = 0.3 of integral action are far too weak: the
  arm falls and swings about the hanging position; computed torque with λf = 0.3 supports
  only 30 % of the model's gravity and falls too. :func:`sds_linearisation` shows that this
  is not a matter of sampling: the continuous-time SDS loop linearised at θd has eigenvalues
  with real parts up to +2.5 1/s (nominal) and +3.1 1/s (perturbed) with the paper's gains,
  and at most −2.3 and −1.3 1/s with the project's.
* ``"project"``: SDS λp = 2, kv = 8, λf = 0.5, Λ = 20; computed torque with the *same*
  acceleration field (kp = kv λp = 16, kv = 8) and λf = 0.9. Why:

  - ``a = kv (s − θ̇)`` with ``kv = 4 λp`` makes the ideal reference motion
    ``ẍ + kv ẋ + kv λp x = 0`` critically damped (double pole at −4 1/s), so it reaches the
    0.05 tolerance in ~2 s on the nominal arm, as the paper's "2–4 s";
  - Λ M̂ must beat the gravity stiffness (≈ 100–210 N m/rad over M̂22 ≈ 7 kg m²): Λ ≳ 15;
    Λ = 20 works on both arms at both periods, and Λ T ≤ 1 keeps the sampled integrator
    stable at T = 0.05 s;
  - λf = 0.5: the finite-difference θ̈ lags a sample, and the loop
    ``θ̈_k ≈ −λf M̂ M⁻¹ θ̈_{k−1} + …`` needs λf M̂ M⁻¹ < 1; 0.5 leaves a margin of 2 on the
    nominal arm (λf from 0.5 to 0.9 all work);
  - computed torque λf = 0.9: "slightly underestimated inverse dynamics" (λf < 1, as the
    paper); it leaves ``(1 − λf)`` of the gravity uncompensated, a steady error of
    ≈ 0.1 Ĝ / (λf kp M̂) ≈ 0.05 rad (the paper reports 0.04–0.06 rad).

  The choice is not a knife edge: every λf in {0.5, 0.7, 0.9} with Λ in {15, 20} reaches θd
  in all four runs. Its limits are the ones reasoned above: Λ = 10 is too weak for the
  perturbed arm (not reached within 20 s), Λ = 40 makes the slow-sampled loop diverge
  (Λ T = 2), and λf = 1.2 diverges on the nominal arm (the lagging θ̈ loop, λf M̂ M⁻¹ > 1).

Computed torque and the sampling rate: on the consistent arm these gains give computed torque
practically the same motion at 0.01 s and at 0.05 s; it fails to reach θd at both periods
because λf < 1 leaves a steady error (0.057 rad nominal) above the paper's tolerance, and on
the perturbed arm it cannot hold the doubled masses up at all. The paper's stronger claim,
that slow sampling by itself stops computed torque, did not reproduce.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import sim

__all__ = [
    "ARM_HORIZON",
    "ARM_START",
    "ARM_TARGET",
    "ARM_TOLERANCE",
    "CONTROL_PERIODS",
    "GAINS",
    "ArmExperiment",
    "ArmRun",
    "arm_controller",
    "run_arm_case",
    "run_arm_experiment",
    "sds_linearisation",
]

ARM_START = np.array([0.0332, 0.0125, 1.0529])
ARM_TARGET = np.array([0.1044, 1.1156, 0.6828])
ARM_TOLERANCE = 0.05
ARM_HORIZON = 20.0
ARM_STEP = 0.01
CONTROL_PERIODS = (0.01, 0.05)
ARM_PRESETS = {"nominal": sim.ArmParams.nominal, "perturbed": sim.ArmParams.perturbed}

#: The two sets of gains, per controller, as keyword arguments of ArmSDS / ComputedTorque.
GAINS = {
    "paper": {
        "sds": {"position_gain": 8.0, "velocity_gain": 1.0, "feedforward_gain": 0.3,
                "feedback_gain": 0.3},
        "computed_torque": {"position_gain": 8.0, "velocity_gain": 1.0,
                            "feedforward_gain": 0.3},
    },
    "project": {
        "sds": {"position_gain": 2.0, "velocity_gain": 8.0, "feedforward_gain": 0.5,
                "feedback_gain": 20.0},
        "computed_torque": {"position_gain": 16.0, "velocity_gain": 8.0,
                            "feedforward_gain": 0.9},
    },
}


def arm_controller(controller: str, gains: str = "project", target=ARM_TARGET,
                   model: sim.ArmParams | None = None):
    """The controller of one run: ``"sds"`` (ArmSDS) or ``"computed_torque"``.

    Parameters
    ----------
    controller : {"sds", "computed_torque"}
    gains : {"paper", "project"} or dict
        A key of :data:`GAINS` or the keyword arguments themselves.
    target : array_like of shape (3,)
    model : ArmParams, optional
        Parameters of Ψ̂0 (default nominal).
    """
    if controller not in ("sds", "computed_torque"):
        raise ValueError(f"controller must be 'sds' or 'computed_torque', got {controller!r}")
    if isinstance(gains, str):
        if gains not in GAINS:
            raise ValueError(f"gains must be one of {sorted(GAINS)}, got {gains!r}")
        gains = GAINS[gains][controller]
    phi_hat = sim.ArmPhiHat(sim.ArmParams.nominal() if model is None else model)
    if controller == "sds":
        return sim.ArmSDS(phi_hat, target, **gains)
    return sim.ComputedTorque(phi_hat, target, **gains)


def sds_linearisation(gains="project", arm: str = "nominal", target=ARM_TARGET,
                      model: sim.ArmParams | None = None) -> np.ndarray:
    """Eigenvalues of the continuous-time SDS loop of the arm, linearised at θd.

    The loop without sampling: ``z = (θ, θ̇, w)``, the algebraic loop
    ``M θ̈ + h = λf M̂ (a − θ̈) + w`` solved for θ̈, ``ẇ = Λ M̂ (a − θ̈)``, at its equilibrium
    ``(θd, 0, G(θd))``; the Jacobian by central differences (step 1e-6). A positive real part
    means no gains can be blamed on sampling: the loop is unstable at θd as such.

    Parameters
    ----------
    gains : {"paper", "project"} or dict
        SDS gains (``GAINS[...]["sds"]`` or the keyword arguments of ArmSDS).
    arm : {"nominal", "perturbed"}
    target : array_like of shape (3,)
    model : ArmParams, optional
        Ψ̂0's parameters (default nominal).

    Returns
    -------
    ndarray of shape (9,), complex, sorted by real part
    """
    g = GAINS[gains]["sds"] if isinstance(gains, str) else gains
    plant = ARM_PRESETS[arm]()
    model = sim.ArmParams.nominal() if model is None else model
    target = np.asarray(target, dtype=float)
    lp, kv = g["position_gain"], g["velocity_gain"]
    lf, big_lambda = g["feedforward_gain"], g["feedback_gain"]

    def rhs(z):
        theta, omega, w = z[:3], z[3:6], z[6:]
        a = kv * (lp * (target - theta) - omega)
        inertia, inertia_hat = sim.arm_inertia(theta, plant), sim.arm_inertia(theta, model)
        acc = np.linalg.solve(inertia + lf * inertia_hat,
                              lf * inertia_hat @ a + w - sim.arm_bias(theta, omega, plant))
        return np.concatenate([omega, acc, big_lambda * inertia_hat @ (a - acc)])

    z0 = np.concatenate([target, np.zeros(3), sim.arm_gravity(target, plant)])
    h = 1e-6
    jacobian = np.column_stack([(rhs(z0 + h * e) - rhs(z0 - h * e)) / (2 * h)
                                for e in np.eye(9)])
    eigenvalues = np.linalg.eigvals(jacobian)
    return eigenvalues[np.argsort(eigenvalues.real)]


@dataclass
class ArmRun:
    """One run of Figs. 7/8.

    Attributes
    ----------
    controller, arm, gains : str
    control_period : float
    result : SimulationResult
        The run to the horizon.
    time_to_reach : float or None
        First time with ``Σ|θ − θd| + Σ|θ̇| < 0.05``.
    """

    controller: str
    arm: str
    control_period: float
    gains: str
    result: sim.SimulationResult
    time_to_reach: float | None

    @property
    def reached(self) -> bool:
        return self.time_to_reach is not None

    @property
    def final_theta(self) -> np.ndarray:
        return self.result.state[-1, :3]

    @property
    def final_error(self) -> float:
        """max |θ − θd| at the end of the run, rad."""
        return float(np.max(np.abs(self.final_theta - ARM_TARGET)))

    @property
    def error_at_reach(self) -> float | None:
        if self.time_to_reach is None:
            return None
        k = int(np.searchsorted(self.result.t, self.time_to_reach - 1e-9))
        return float(np.max(np.abs(self.result.state[k, :3] - ARM_TARGET)))

    @property
    def label(self) -> str:
        return f"{self.controller}/{self.arm}/T={self.control_period:g}/{self.gains}"

    def summary(self) -> dict:
        return {
            "controller": self.controller,
            "arm": self.arm,
            "control_period": self.control_period,
            "gains": self.gains,
            "reached": self.reached,
            "time_to_reach": self.time_to_reach,
            "final_theta": self.final_theta.tolist(),
            "final_error": self.final_error,
            "error_at_reach": self.error_at_reach,
            "horizon": float(self.result.t_final),
            "status": self.result.status,
            "max_abs_torque": np.abs(self.result.control).max(axis=0).tolist(),
        }


def _time_to_reach(result, target, tolerance) -> float | None:
    n = target.shape[0]
    criterion = (np.abs(result.state[:, :n] - target).sum(axis=1)
                 + np.abs(result.state[:, n:]).sum(axis=1))
    hits = np.nonzero(criterion < tolerance)[0]
    return float(result.t[hits[0]]) if hits.size else None


def run_arm_case(controller: str, arm: str, control_period: float, gains: str = "project",
                 horizon: float = ARM_HORIZON, sensor: str = "finite_difference") -> ArmRun:
    """One run to ``horizon`` (see the module docstring for the protocol).

    Parameters
    ----------
    controller : {"sds", "computed_torque"}
    arm : {"nominal", "perturbed"}
    control_period : float
        A multiple of dt = 0.01 s.
    gains : {"paper", "project"}
    horizon : float
        Length of the run in s.
    sensor : str
        How θ̈ is measured (see :mod:`sim._sensors`).
    """
    if arm not in ARM_PRESETS:
        raise ValueError(f"arm must be one of {sorted(ARM_PRESETS)}, got {arm!r}")
    plant = sim.Arm(ARM_PRESETS[arm]())
    x0 = np.concatenate([ARM_START, np.zeros(3)])
    result = sim.simulate(plant, arm_controller(controller, gains), x0, horizon,
                          step=ARM_STEP, control_period=control_period, sensor=sensor)
    return ArmRun(controller, arm, float(control_period), gains, result,
                  _time_to_reach(result, ARM_TARGET, ARM_TOLERANCE))


@dataclass
class ArmExperiment:
    """All runs of Section 3.2."""

    runs: list
    horizon: float

    def find(self, controller, arm, control_period, gains="project") -> ArmRun:
        for run in self.runs:
            if (run.controller, run.arm, run.gains) == (controller, arm, gains) and \
                    abs(run.control_period - control_period) < 1e-12:
                return run
        raise KeyError((controller, arm, control_period, gains))

    def to_json(self) -> dict:
        """The JSON of ``pda-net reproduce arm --json``."""
        linearised = {
            g: {arm: float(sds_linearisation(g, arm).real.max())
                for arm in ("nominal", "perturbed")}
            for g in sorted({run.gains for run in self.runs})}
        return {
            "gains": GAINS,
            "sds_linearised_max_real_eigenvalue": linearised,
            "protocol": {
                "start": ARM_START.tolist(), "target": ARM_TARGET.tolist(),
                "step": ARM_STEP, "control_periods": list(CONTROL_PERIODS),
                "tolerance": ARM_TOLERANCE, "horizon": self.horizon,
                "sensor": "finite_difference", "integrator": "euler",
                "note": ("runs continue to the horizon; time_to_reach is the first time "
                         "sum|theta-theta_d| + sum|thetadot| < tolerance, final_* are at the "
                         "horizon"),
            },
            "runs": [run.summary() for run in self.runs],
        }


def run_arm_experiment(quick: bool = False, gains=("project", "paper"),
                       horizon: float = ARM_HORIZON) -> ArmExperiment:
    """Run the eight runs of Figs. 7/8 for each set of ``gains``.

    The arm runs are cheap in the compiled loop (2000 steps each), so ``quick`` runs the same
    protocol: the 20 s horizon is part of the claims (computed torque at 0.05 s must not
    reach θd within 20 s).
    """
    del quick  # same protocol; kept for a uniform signature
    runs = [run_arm_case(controller, arm, period, g, horizon)
            for g in gains
            for controller in ("sds", "computed_torque")
            for arm in ("nominal", "perturbed")
            for period in CONTROL_PERIODS]
    return ArmExperiment(runs, horizon)
