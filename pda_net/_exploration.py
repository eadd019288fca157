"""Exploration: drive a plant of :mod:`sim` with random actions and record what it does.

The PDA map is learned in free space from ``(position, direction of motion, action)``
triples. Each triple here comes from placing the plant at a random position of its operating
region, applying a random action, and measuring the plant's response:

* **bioreactor** (2-D state space): position ``c``, direction of motion ``ċ`` (measured over
  one Euler step of the plant, exactly what the protocol's simulator does), action
  ``(u, feed)`` drawn around the hold-still (equilibrium) control at ``c``;
* **arm** (3-D configuration space, the simplified inverse dynamics Ψ0): position θ at rest
  (θ̇ = 0), "direction of motion" the measured acceleration θ̈, action a torque drawn around
  the arm's gravity-compensating (holding) torque. At rest the Coriolis, centrifugal and
  friction terms vanish, so the triples sample ``Ψ0(θ, θ̈) = M(θ) θ̈ + G(θ)`` exactly; when the
  arm moves under control those terms act as an additive perturbation that SDS compensates.

Every random number is drawn with one ``rng.random`` call of shape ``(n, dim)`` per batch, so
the stream of triples does not depend on how it is cut into batches (two batches of 100 give
the same triples as one of 200). The generator's state is JSON-serialisable, which lets
training be checkpointed and resumed bit for bit.
"""

from __future__ import annotations

import json
import numbers
from dataclasses import dataclass

import numpy as np

__all__ = [
    "ARM_START",
    "ARM_TARGET",
    "BIOREACTOR_SET_POINTS",
    "Exploration",
    "OperatingRegion",
    "default_region",
]

# The protocols of Section 3 (REFERENCE §2-3): the bioreactor's start steady state and its two
# targets, the arm's start and target configurations.
BIOREACTOR_SET_POINTS = np.array([[0.1237, 0.8760], [0.1287, 0.8688], [0.1737, 0.7978]])
ARM_START = np.array([0.0332, 0.0125, 1.0529])
ARM_TARGET = np.array([0.1044, 1.1156, 0.6828])


@dataclass(frozen=True)
class OperatingRegion:
    """An axis-aligned box of positions (states or configurations).

    Parameters
    ----------
    low, high : tuple of float
        Corners, ``low < high`` componentwise.
    """

    low: tuple
    high: tuple

    def __post_init__(self):
        low = np.asarray(self.low, dtype=np.float64)
        high = np.asarray(self.high, dtype=np.float64)
        if low.ndim != 1 or low.shape != high.shape:
            raise ValueError(f"low and high must be 1-D of equal length, got {low.shape}, "
                             f"{high.shape}")
        if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
            raise ValueError("low and high must be finite")
        if not np.all(low < high):
            raise ValueError(f"need low < high componentwise, got {low} and {high}")
        object.__setattr__(self, "low", tuple(float(v) for v in low))
        object.__setattr__(self, "high", tuple(float(v) for v in high))

    @property
    def dim(self):
        return len(self.low)

    def scale(self, unit):
        """Map points of the unit cube (n, dim) into the box."""
        low = np.asarray(self.low)
        return low + (np.asarray(self.high) - low) * unit

    def contains(self, q):
        """Boolean mask of which rows of ``q`` (n, dim) lie in the box."""
        q = np.atleast_2d(q)
        return np.all((q >= np.asarray(self.low)) & (q <= np.asarray(self.high)), axis=1)


def default_region(plant):
    """The operating region of a plant's protocol.

    Bioreactor: ``c1 ∈ [0.10, 0.20]``, ``c2 ∈ [0.76, 0.90]``, a box around the three set
    points (0.1237, 0.8760), (0.1287, 0.8688), (0.1737, 0.7978) with a margin of at least 0.02
    on every side, so the straight-line paths of the speed field stay well inside.

    Arm: ``θ1 ∈ [−0.10, 0.25]``, ``θ2 ∈ [−0.25, 1.35]``, ``θ3 ∈ [0.45, 1.30]``, the box spanned
    by the start (0.0332, 0.0125, 1.0529) and the target (0.1044, 1.1156, 0.6828) with margins
    of 0.13-0.26 rad for the transients of the controlled motion.
    """
    if plant == "bioreactor":
        return OperatingRegion((0.10, 0.76), (0.20, 0.90))
    if plant == "arm":
        return OperatingRegion((-0.10, -0.25, 0.45), (0.25, 1.35, 1.30))
    raise ValueError(f"plant must be 'bioreactor' or 'arm', got {plant!r}")


# Action ranges, as half-widths of a uniform distribution around the hold-still action (the
# action under which the plant does not move: the bioreactor's equilibrium control at c, the
# arm's gravity torque at θ). Centring the excitation there makes the measured velocities
# symmetric about zero, so Φ̂(q, 0) = b̂(q) - what SDS uses at a set point - is interpolated,
# not extrapolated from velocities far from zero: A(q) changes quickly with q (A21 = −c2/c1),
# and a velocity offset would leak that change into the slope of b̂, the very slope that
# decides whether the loop is stable at the unstable set point. Bioreactor: ±0.3 on both the
# flow rate and the feed (the feed's column of B is ~5x weaker near the set points, so it
# gets the same range, not a smaller one, to keep the learning problem conditioned; the feed
# may go negative here - Eq. 9 is only used as a model). Arm: torque offsets around the
# holding torque that give accelerations of a few rad/s², the size the SDS acceleration
# field asks for; the base joint gets as much torque as the shoulder because its inertia
# M11 ≈ 12-20 kg m² is 2-3x the others', and a weakly excited direction is learned slowly
# by the delta rule.
_BIOREACTOR_ACTION_HALF_RANGE = np.array([0.3, 0.3])
_ARM_TORQUE_HALF_RANGE = np.array([60.0, 60.0, 30.0])


class Exploration:
    """A stream of exploration triples ``(q, qdot, u)`` from a plant of :mod:`sim`.

    Parameters
    ----------
    plant : {"bioreactor", "arm"}
    params : BioreactorParams or ArmParams, optional
        The explored plant's physical parameters (default: the paper's nominal plant).
    region : OperatingRegion, optional
        Where positions are drawn (default: :func:`default_region`).
    random_state : int, tuple of int, or None
        Seed (entropy of a :class:`numpy.random.SeedSequence`) of the generator.

    Attributes
    ----------
    rng_ : numpy.random.Generator
    n_samples_drawn_ : int
    """

    def __init__(self, plant, *, params=None, region=None, random_state=None):
        if plant not in ("bioreactor", "arm"):
            raise ValueError(f"plant must be 'bioreactor' or 'arm', got {plant!r}")
        import sim

        self.plant = plant
        if params is None:
            params = sim.BioreactorParams() if plant == "bioreactor" else sim.ArmParams.nominal()
        expected = sim.BioreactorParams if plant == "bioreactor" else sim.ArmParams
        if not isinstance(params, expected):
            raise TypeError(f"params must be a {expected.__name__}, got "
                            f"{type(params).__name__}")
        self.params = params
        self.region = default_region(plant) if region is None else region
        if not isinstance(self.region, OperatingRegion):
            raise TypeError(f"region must be an OperatingRegion, got {type(region).__name__}")
        want_dim = 2 if plant == "bioreactor" else 3
        if self.region.dim != want_dim:
            raise ValueError(f"region must be {want_dim}-D for the {plant}, got "
                             f"{self.region.dim}-D")
        self.random_state = _check_seed(random_state)
        self.rng_ = np.random.default_rng(random_state)
        self.n_samples_drawn_ = 0

    @property
    def state_dim(self):
        return self.region.dim

    @property
    def control_dim(self):
        return 2 if self.plant == "bioreactor" else 3

    def sample(self, n_samples):
        """Draw the next ``n_samples`` triples.

        Returns
        -------
        q : ndarray of shape (n_samples, state_dim)
        qdot : ndarray of shape (n_samples, state_dim)
            ``ċ`` (bioreactor) or θ̈ (arm).
        u : ndarray of shape (n_samples, control_dim)
        """
        if isinstance(n_samples, bool) or not isinstance(n_samples, numbers.Integral):
            raise TypeError(f"n_samples must be an int, got {n_samples!r}")
        if n_samples < 0:
            raise ValueError(f"n_samples must be >= 0, got {n_samples}")
        n = int(n_samples)
        unit = self.rng_.random((n, self.state_dim + self.control_dim))
        q = self.region.scale(unit[:, : self.state_dim])
        action_unit = unit[:, self.state_dim:]
        if self.plant == "bioreactor":
            u, qdot = _explore_bioreactor(q, action_unit, self.params)
        else:
            u, qdot = _explore_arm(q, action_unit, self.params)
        self.n_samples_drawn_ += n
        return q, qdot, u

    # -- checkpointing --------------------------------------------------------------
    def get_state(self):
        """The generator state and counters as a JSON string."""
        return json.dumps({"bit_generator": self.rng_.bit_generator.state,
                           "n_samples_drawn": self.n_samples_drawn_})

    def set_state(self, state):
        """Restore what :meth:`get_state` returned."""
        try:
            data = json.loads(state)
            bit_state = data["bit_generator"]
            drawn = int(data["n_samples_drawn"])
            rng = np.random.default_rng()
            if bit_state.get("bit_generator") != type(rng.bit_generator).__name__:
                raise ValueError(f"unknown bit generator {bit_state.get('bit_generator')!r}")
            rng.bit_generator.state = bit_state
        except (TypeError, KeyError, json.JSONDecodeError) as exc:
            raise ValueError(f"not an exploration state: {exc}") from exc
        self.rng_ = rng
        self.n_samples_drawn_ = drawn
        return self


def _check_seed(seed):
    if seed is None:
        return None
    words = seed if isinstance(seed, (tuple, list)) else (seed,)
    for word in words:
        if isinstance(word, bool) or not isinstance(word, numbers.Integral):
            raise TypeError(f"random_state must be an int, a tuple of ints or None, got "
                            f"{seed!r}")
        if word < 0:
            raise ValueError(f"random_state must be non-negative, got {seed!r}")
    return tuple(int(w) for w in seed) if isinstance(seed, (tuple, list)) else int(seed)


def _explore_bioreactor(c, action_unit, params, dt=0.01):
    """Actions around the hold-still control and the velocities they cause.

    ċ is measured over one Euler step of the plant, (c(t + dt) − c(t))/dt.
    """
    from sim import bioreactor_equilibrium_control, bioreactor_rhs

    control = np.empty_like(c)
    cdot = np.empty_like(c)
    for i in range(c.shape[0]):
        hold = bioreactor_equilibrium_control(c[i], params)
        control[i] = hold + _BIOREACTOR_ACTION_HALF_RANGE * (2.0 * action_unit[i] - 1.0)
        after = c[i] + dt * bioreactor_rhs(c[i], control[i], params)
        cdot[i] = (after - c[i]) / dt
    return control, cdot


def _explore_arm(theta, action_unit, params, dt=0.01):
    """Torques around the holding torque at rest and the accelerations they cause.

    θ̈ is measured over one Euler step from rest, (θ̇(t + dt) − 0)/dt.
    """
    from sim import arm_forward_dynamics, arm_gravity

    rest = np.zeros(3)
    torque = np.empty_like(theta)
    thetaddot = np.empty_like(theta)
    for i in range(theta.shape[0]):
        hold = arm_gravity(theta[i], params)
        torque[i] = hold + _ARM_TORQUE_HALF_RANGE * (2.0 * action_unit[i] - 1.0)
        velocity_after = rest + dt * arm_forward_dynamics(theta[i], rest, torque[i], params)
        thetaddot[i] = velocity_after / dt
    return torque, thetaddot
