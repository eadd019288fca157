"""The learned Φ̂ against the analytic model, and under SDS in the protocols of Section 3.

* :func:`evaluate_network`: what ``pda-net evaluate`` reports - the geometry (nodes, edges,
  quantisation error, agreement with the induced Delaunay graph) and the PDA map against the
  analytic inverse dynamics on held-out states and velocities of the operating region: the
  relative error ``‖Φ̂ − Φ‖/‖Φ‖`` (median, 90th percentile) and the fraction of states where
  the sign-properness conditions of Theorem 2.4 hold (``λ_min(sym(AᵀÂ)) > 0`` and
  ``λ_min(ÂᵀÂ) > 0``, with ``A = B(c)⁻¹`` for the bioreactor and ``A = M(θ)`` for the arm).
* :func:`learning_curves`: the same error against the number of exploration samples and of
  nodes.
* :func:`run_bioreactor_protocol` / :func:`run_arm_protocol`: the closed loops of Section 3
  driven by a given Φ̂ (first-order SDS or feed-forward only; the arm's SDS or feed-forward
  only), with the protocol choices of :mod:`sim.experiments`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pda_net._exploration import ARM_START, ARM_TARGET, Exploration

__all__ = [
    "HELDOUT_SEED",
    "PROJECT_ARM_GAINS",
    "EvaluationResult",
    "analytic_model",
    "evaluate_network",
    "learning_curves",
    "relative_errors",
    "run_arm_protocol",
    "run_bioreactor_protocol",
    "sign_properness_margins",
    "train_network",
]

#: Seed of the held-out exploration stream: a two-word seed, so no integer training seed can
#: produce the same stream.
HELDOUT_SEED = (2026, 4)

#: Gains of the arm's SDS: the reproduction's "project" gains (sim.experiments, Section 3.2):
#: λp = 2, kv = 8 (critically damped reference motion, poles at −4 1/s), λf = 0.5 (the
#: finite-difference θ̈ lags a sample; λf M̂ M⁻¹ < 1 keeps that loop stable), Λ = 20 (Λ M̂ has
#: to beat the destabilising gravity stiffness of the consistent arm, ~100-210 N m/rad).
#: With the analytic Ψ̂0 they reach θd on the nominal and the perturbed arm.
PROJECT_ARM_GAINS = {"position_gain": 2.0, "velocity_gain": 8.0, "feedforward_gain": 0.5,
                     "feedback_gain": 20.0}


def _plant_params(plant, params):
    import sim

    if params is not None:
        return params
    return sim.BioreactorParams() if plant == "bioreactor" else sim.ArmParams.nominal()


def analytic_model(plant, params=None):
    """The true ``A(q)`` and ``Φ(q, q̇)`` of a plant, batched.

    Returns
    -------
    A : callable (N, n) -> (N, m, n)
        ``B(c)⁻¹`` (bioreactor) or ``M(θ)`` (arm).
    phi : callable ((N, n), (N, n)) -> (N, m)
        ``B(c)⁻¹(ċ − f(c))`` or ``Ψ0(θ, θ̈) = M(θ)θ̈ + G(θ)``.
    """
    import sim

    params = _plant_params(plant, params)
    if plant == "bioreactor":
        def A(q):
            return np.array([np.linalg.inv(sim.bioreactor_input_matrix(c, params)) for c in q])

        def phi(q, qdot):
            return np.array([sim.bioreactor_inverse_dynamics(c, cd, params)
                             for c, cd in zip(q, qdot, strict=True)])
    elif plant == "arm":
        def A(q):
            return np.array([sim.arm_inertia(t, params) for t in q])

        def phi(q, qdot):
            return np.array([sim.arm_simplified_inverse_dynamics(t, a, params)
                             for t, a in zip(q, qdot, strict=True)])
    else:
        raise ValueError(f"plant must be 'bioreactor' or 'arm', got {plant!r}")
    return A, phi


def relative_errors(phi_hat, q, qdot, phi_true):
    """``‖Φ̂(q, q̇) − Φ(q, q̇)‖ / ‖Φ(q, q̇)‖`` per sample, ndarray of shape (N,)."""
    estimate = phi_hat(q, qdot)
    return np.linalg.norm(estimate - phi_true, axis=1) / np.linalg.norm(phi_true, axis=1)


def sign_properness_margins(A_hat, A_true):
    """Smallest eigenvalues of ``sym(AᵀÂ)`` and of ``ÂᵀÂ`` per state.

    Parameters
    ----------
    A_hat, A_true : ndarray of shape (N, m, n)

    Returns
    -------
    cross : ndarray of shape (N,)
        ``λ_min((AᵀÂ + ÂᵀA)/2)``.
    gram : ndarray of shape (N,)
        ``λ_min(ÂᵀÂ)``.
    """
    cross = np.einsum("nki,nkj->nij", A_true, A_hat)
    cross = 0.5 * (cross + cross.transpose(0, 2, 1))
    gram = np.einsum("nki,nkj->nij", A_hat, A_hat)
    gram = 0.5 * (gram + gram.transpose(0, 2, 1))
    return np.linalg.eigvalsh(cross)[:, 0], np.linalg.eigvalsh(gram)[:, 0]


@dataclass
class EvaluationResult:
    """What ``pda-net evaluate`` reports (see :func:`evaluate_network`)."""

    nodes: int
    edges: int
    quantization_error: float
    delaunay_agreement: float
    phi_relative_error_median: float
    phi_relative_error_p90: float
    sign_proper_fraction: float
    extra: dict = field(default_factory=dict)
    relative_error: np.ndarray | None = None
    A_hat: np.ndarray | None = None
    A_true: np.ndarray | None = None
    states: np.ndarray | None = None

    def to_json(self):
        """The JSON object of ``pda-net evaluate --json`` (plus ``"details"``)."""
        out = {
            "nodes": int(self.nodes),
            "edges": int(self.edges),
            "quantization_error": float(self.quantization_error),
            "delaunay_agreement": float(self.delaunay_agreement),
            "phi_relative_error_median": float(self.phi_relative_error_median),
            "phi_relative_error_p90": float(self.phi_relative_error_p90),
            "sign_proper_fraction": float(self.sign_proper_fraction),
        }
        if self.extra:
            out["details"] = self.extra
        return out


def evaluate_network(network, plant, *, params=None, n_heldout=2000, seed=HELDOUT_SEED):
    """The learned network against the analytic model on held-out data.

    Parameters
    ----------
    network : PDANetwork
        Trained (past its development phase).
    plant : {"bioreactor", "arm"}
    params : BioreactorParams or ArmParams, optional
        The plant the network explored (default nominal).
    n_heldout : int, default 2000
        Held-out triples drawn like the exploration (another stream, :data:`HELDOUT_SEED`).
    seed : int or tuple of int

    Returns
    -------
    EvaluationResult
    """
    from pda_net._delaunay import delaunay_agreement

    phi_hat = network.phi_hat
    params = _plant_params(plant, params)
    q, qdot, _ = Exploration(plant, params=params, random_state=seed).sample(n_heldout)
    A_fn, phi_fn = analytic_model(plant, params)
    A_true = A_fn(q)
    rel = relative_errors(phi_hat, q, qdot, phi_fn(q, qdot))
    A_hat = phi_hat.A_hat(q)
    cross, gram = sign_properness_margins(A_hat, A_true)
    proper = (cross > 0) & (gram > 0)
    a_rel = np.linalg.norm(A_hat - A_true, axis=(1, 2)) / np.linalg.norm(A_true, axis=(1, 2))
    agreement = delaunay_agreement(network.nodes_, network.edges_, q)
    extra = {
        "plant": plant,
        "n_heldout": int(n_heldout),
        "A_relative_error_median": float(np.median(a_rel)),
        "A_relative_error_p90": float(np.percentile(a_rel, 90)),
        "lambda_min_cross_min": float(cross.min()),
        "lambda_min_cross_median": float(np.median(cross)),
        "lambda_min_gram_min": float(gram.min()),
        "delaunay_precision": float(agreement.precision),
        "delaunay_recall": float(agreement.recall),
        "coverage": float(network.geometry_.coverage(q)),
        "rank_deficient_nodes": int(phi_hat.rank_deficient_nodes().size),
        "n_samples_seen": int(network.n_samples_seen_),
    }
    return EvaluationResult(
        nodes=int(network.nodes_.shape[0]),
        edges=int(network.edges_.shape[0]),
        quantization_error=float(network.geometry_.quantization_error(q)),
        delaunay_agreement=float(agreement.agreement),
        phi_relative_error_median=float(np.median(rel)),
        phi_relative_error_p90=float(np.percentile(rel, 90)),
        sign_proper_fraction=float(proper.mean()),
        extra=extra,
        relative_error=rel,
        A_hat=A_hat,
        A_true=A_true,
        states=q,
    )


def train_network(plant, n_nodes, n_samples, *, seed=0, batch_size=5000, params=None,
                  network_params=None, progress=None):
    """Explore ``plant`` and train a fresh network on ``n_samples`` triples.

    Parameters
    ----------
    plant : {"bioreactor", "arm"}
    n_nodes, n_samples : int
    seed : int
        Seeds both the exploration and the network.
    batch_size : int
    params : plant parameters, optional
    network_params : dict, optional
        Further keyword arguments of :class:`~pda_net.PDANetwork`.
    progress : callable (n_done) -> None, optional

    Returns
    -------
    network : PDANetwork
    exploration : Exploration
    """
    from pda_net._network import PDANetwork

    exploration = Exploration(plant, params=params, random_state=seed)
    network = PDANetwork(n_nodes, random_state=seed, **(network_params or {}))
    _feed(network, exploration, 0, n_samples, batch_size, progress)
    return network, exploration


def _feed(network, exploration, done, until, batch_size, progress=None):
    """Train on the exploration stream from ``done`` to ``until`` samples, in batches that
    start at multiples of ``batch_size`` (so the result does not depend on where a caller
    stops in between)."""
    while done < until:
        n = min(batch_size - done % batch_size, until - done)
        network.partial_fit(*exploration.sample(n))
        done += n
        if progress is not None:
            progress(done)
    return done


def learning_curves(plant, *, sample_counts, node_counts, n_nodes, n_samples, seed=0,
                    params=None, n_heldout=1000, network_params=None, batch_size=5000):
    """Held-out error of Φ̂ against the number of exploration samples and of nodes.

    Parameters
    ----------
    plant : {"bioreactor", "arm"}
    sample_counts : sequence of int
        Total exploration samples (development phase included) for the curve over samples,
        with ``n_nodes`` nodes; one network is trained through them in order.
    node_counts : sequence of int
        Node counts for the curve over nodes, each trained on ``n_samples`` samples.
    n_nodes, n_samples : int
    seed : int
    batch_size : int
        Exploration batch size of the training (as in :func:`train_network`); with the
        model's own batch size the last point of each curve is the model itself.

    Returns
    -------
    dict
        ``{"samples": {"n": [...], "median": [...], "p90": [...], "sign_proper": [...]},
        "nodes": {...}}`` (entries None where the network was still developing).
    """
    from pda_net._network import PDANetwork

    params = _plant_params(plant, params)
    q, qdot, _ = Exploration(plant, params=params, random_state=HELDOUT_SEED).sample(n_heldout)
    A_fn, phi_fn = analytic_model(plant, params)
    phi_true = phi_fn(q, qdot)
    A_true = A_fn(q)

    def score(network):
        if network.phase_ != "pda" or not hasattr(network.pda_, "bias_weights_"):
            return None, None, None
        rel = relative_errors(network.phi_hat, q, qdot, phi_true)
        cross, gram = sign_properness_margins(network.phi_hat.A_hat(q), A_true)
        return (float(np.median(rel)), float(np.percentile(rel, 90)),
                float(((cross > 0) & (gram > 0)).mean()))

    curves = {"samples": {"n": [], "median": [], "p90": [], "sign_proper": [],
                          "n_nodes": int(n_nodes)},
              "nodes": {"n": [], "median": [], "p90": [], "sign_proper": [],
                        "n_samples": int(n_samples)}}
    exploration = Exploration(plant, params=params, random_state=seed)
    network = PDANetwork(n_nodes, random_state=seed, **(network_params or {}))
    done = 0
    for count in sorted(int(c) for c in sample_counts):
        if count > done:
            done = _feed(network, exploration, done, count, batch_size)
        med, p90, proper = score(network)
        for key, value in (("n", count), ("median", med), ("p90", p90),
                           ("sign_proper", proper)):
            curves["samples"][key].append(value)
    for nodes in sorted(int(n) for n in node_counts):
        net, _ = train_network(plant, nodes, n_samples, seed=seed, params=params,
                               network_params=network_params, batch_size=batch_size)
        med, p90, proper = score(net)
        for key, value in (("n", nodes), ("median", med), ("p90", p90),
                           ("sign_proper", proper)):
            curves["nodes"][key].append(value)
    return curves


# ---------------------------------------------------------------------------------------
# closed loops of Section 3 with a given Φ̂


@dataclass
class ProtocolRun:
    """A closed-loop protocol run with a given Φ̂.

    Attributes
    ----------
    t, state, control : ndarray
        The whole run, phases concatenated.
    final_error_percent : list of list of float
        Bioreactor: per phase, ``100 (c − c*)/c*`` at the end of the phase.
    final_error : float
        Arm: ``max |θ − θd|`` at the horizon (rad); bioreactor: the largest ``|e_i|`` in % at
        the ends of the phases.
    reached : bool
    time_to_reach : float or None
        Arm: first time with ``Σ|θ − θd| + Σ|θ̇| < 0.05``.
    status : str
    """

    t: np.ndarray
    state: np.ndarray
    control: np.ndarray
    final_error: float
    reached: bool
    status: str
    final_error_percent: list | None = None
    time_to_reach: float | None = None
    results: list = field(default_factory=list)

    def summary(self):
        return {"final_error": float(self.final_error), "reached": bool(self.reached),
                "status": self.status, "final_error_percent": self.final_error_percent,
                "time_to_reach": self.time_to_reach}


def run_bioreactor_protocol(phi_hat, *, feedback=True, params=None, tolerance_percent=0.5):
    """The two-phase set-point protocol of Section 3.1 driven by ``phi_hat``.

    Start at the steady state (0.1237, 0.8760), phase 1 target (0.1287, 0.8688), phase 2
    target (0.1737, 0.7978); speed field ``λ (c* − c)``, λ = 0.3 1/s; Λ = 1; Euler at
    dt = 0.01 s, zero-order hold 0.5 s, 50 s per phase; ċ measured by finite differences
    over the hold; ``w(0) = 0`` carried from phase 1 into phase 2 (the choices of
    :mod:`sim.experiments`).

    Parameters
    ----------
    phi_hat : PhiHat
    feedback : bool, default True
        First-order SDS (True) or feed-forward alone ``u = Φ̂(c, v(c))`` (False).
    params : BioreactorParams, optional
        The true plant.
    tolerance_percent : float
        ``reached`` when every phase ends within this many percent of its set point.

    Returns
    -------
    ProtocolRun
    """
    import sim
    from sim.experiments import BioreactorProtocol

    protocol = BioreactorProtocol()
    plant = sim.Bioreactor(_plant_params("bioreactor", params))
    state = np.asarray(protocol.start, dtype=float)
    integrator = None
    results, finals = [], []
    for target in protocol.targets:
        target = np.asarray(target, dtype=float)
        field_ = sim.LinearSpeedField(target, protocol.speed_gain)
        if feedback:
            controller = sim.FirstOrderSDS(phi_hat, field_, protocol.feedback_gain,
                                           initial_integrator=integrator)
        else:
            controller = sim.FeedForwardOnly(phi_hat, field_)
        result = sim.simulate(plant, controller, state, protocol.phase_duration,
                              step=protocol.step, control_period=protocol.control_period,
                              sensor=protocol.sensor)
        results.append(result)
        state = result.state[-1]
        finals.append((100.0 * (state - target) / target).tolist())
        integrator = controller.w.copy() if np.any(controller.w) else None
        if result.status == "diverged":
            break
    worst = float(np.max(np.abs(finals))) if len(finals) == len(protocol.targets) else np.inf
    offsets = np.cumsum([0.0] + [r.t_final for r in results[:-1]])
    return ProtocolRun(
        t=np.concatenate([r.t + o for r, o in zip(results, offsets, strict=True)]),
        state=np.concatenate([r.state for r in results]),
        control=np.concatenate([r.control for r in results]),
        final_error=worst,
        reached=bool(worst <= tolerance_percent),
        status=results[-1].status,
        final_error_percent=finals,
        results=results,
    )


def run_arm_protocol(phi_hat, *, arm="nominal", control_period=0.01, gains=None,
                     feedback=True, horizon=20.0, tolerance=0.05):
    """The point-to-point task of Section 3.2 driven by ``phi_hat`` (Ψ̂0).

    From θ(0) = (0.0332, 0.0125, 1.0529) at rest to θd = (0.1044, 1.1156, 0.6828); Euler at
    dt = 0.01 s; θ̈ measured by finite differences of θ̇ over the control period; the run
    continues to ``horizon`` and ``reached`` means the paper's criterion
    ``Σ|θ − θd| + Σ|θ̇| < 0.05`` held at some time and ``max |θ − θd| < 1e-3`` at the end.

    Parameters
    ----------
    phi_hat : PhiHat
    arm : {"nominal", "perturbed"}
    control_period : float
    gains : dict, optional
        :class:`sim.ArmSDS` keyword arguments (default :data:`PROJECT_ARM_GAINS`).
    feedback : bool, default True
        SDS (True) or feed-forward alone, ``u = Ψ̂0(θ, a(θ, θ̇))`` (False) with the same
        acceleration field ``a = kv (λp (θd − θ) − θ̇)``.
    horizon, tolerance : float

    Returns
    -------
    ProtocolRun
    """
    import sim

    gains = dict(PROJECT_ARM_GAINS if gains is None else gains)
    params = {"nominal": sim.ArmParams.nominal, "perturbed": sim.ArmParams.perturbed}[arm]()
    if feedback:
        controller = sim.ArmSDS(phi_hat, ARM_TARGET, **gains)
    else:
        field_ = sim.ArmAccelerationField(
            sim.LinearSpeedField(ARM_TARGET, gains["position_gain"]), gains["velocity_gain"])
        controller = sim.FeedForwardOnly(phi_hat, field_)
    x0 = np.concatenate([ARM_START, np.zeros(3)])
    result = sim.simulate(sim.Arm(params), controller, x0, horizon, step=0.01,
                          control_period=control_period, sensor="finite_difference")
    criterion = (np.abs(result.state[:, :3] - ARM_TARGET).sum(axis=1)
                 + np.abs(result.state[:, 3:]).sum(axis=1))
    hits = np.nonzero(criterion < tolerance)[0]
    final = float(np.max(np.abs(result.state[-1, :3] - ARM_TARGET)))
    return ProtocolRun(
        t=result.t, state=result.state, control=result.control, final_error=final,
        reached=bool(hits.size and final < 1e-3), status=result.status,
        time_to_reach=float(result.t[hits[0]]) if hits.size else None, results=[result])

