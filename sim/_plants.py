"""Plant wrappers: the state layout the closed loop steps, around the pure dynamics.

A plant here is a thin object over the pure functions of :mod:`sim._bioreactor` and
:mod:`sim._arm`: it fixes the layout of the state vector ``x`` that the integrator steps,
says which part of ``x`` is the argument ``q`` of the inverse-dynamics estimate Φ̂(q, q̇),
and which signal a sensor differentiates to obtain the measured "velocity" q̇ of Φ̂.

========== ============== ============== ====================== ==========================
plant      state ``x``    ``q`` of Φ̂     measured signal ``y``  measured derivative ``ẏ``
========== ============== ============== ====================== ==========================
bioreactor ``c`` (2,)     ``c``          ``c``                  ``ċ``
arm        ``(θ, θ̇)`` (6,) ``θ``          ``θ̇``                  ``θ̈``
========== ============== ============== ====================== ==========================

For the arm, Φ̂ is the simplified inverse dynamics Ψ̂0(θ, θ̈) = M̂(θ)θ̈ + Ĝ(θ), whose "velocity"
argument is the acceleration (Section 3.2 of the paper), hence the measured θ̈.
"""

from __future__ import annotations

import numpy as np

from sim._arm import ArmParams, arm_forward_dynamics
from sim._bioreactor import BioreactorParams, bioreactor_rhs

__all__ = ["CROSSED_C1", "PLANTS", "Arm", "Bioreactor", "Plant", "crossed_pole", "make_plant"]


class Plant:
    """Base class of the closed-loop plants (state layout + right-hand side).

    Subclasses set the class attributes and implement :meth:`rhs`; the closed loop uses only
    the methods below, so a user's own plant can subclass this and run in the Python engine.

    Attributes
    ----------
    name : str
        Registry name.
    params_type : type
        The frozen parameter dataclass of the plant.
    state_dim : int
        Dimension of the integrated state ``x``.
    control_dim : int
        Dimension of the control.
    phi_state_dim : int
        Dimension of ``q``, the state argument of Φ̂ (and of the measured derivative).
    kernel_code : int or None
        Code of the plant in the compiled loop (:mod:`sim._compiled_loop`); ``None`` runs
        only in the Python engine.
    """

    name: str = ""
    params_type: type = object
    state_dim: int = 0
    control_dim: int = 0
    phi_state_dim: int = 0
    kernel_code: int | None = None

    def __init__(self, params=None):
        if params is None:
            params = self.params_type()
        if not isinstance(params, self.params_type):
            raise TypeError(
                f"params must be a {self.params_type.__name__} for the {self.name} plant, "
                f"got {type(params).__name__}"
            )
        self.params = params

    def __repr__(self):
        return f"{type(self).__name__}({self.params!r})"

    def with_params(self, params) -> Plant:
        """The same plant with other physical parameters (a payload change, say)."""
        return type(self)(params)

    def params_array(self) -> np.ndarray:
        """The parameters as the float64 array the numba kernels take."""
        return self.params.as_array()

    def rhs(self, x: np.ndarray, control: np.ndarray) -> np.ndarray:
        """ẋ = F(x, control), ndarray of shape (state_dim,)."""
        raise NotImplementedError

    def phi_state(self, x: np.ndarray) -> np.ndarray:
        """``q``, the state argument of Φ̂, ndarray of shape (phi_state_dim,)."""
        raise NotImplementedError

    def measured_signal(self, x: np.ndarray) -> np.ndarray:
        """``y``, the signal whose time derivative is the measured q̇ of Φ̂."""
        raise NotImplementedError

    def measured_derivative(self, x: np.ndarray, xdot: np.ndarray) -> np.ndarray:
        """``ẏ`` given ``x`` and ``ẋ``: the exact value of the measured q̇ of Φ̂."""
        raise NotImplementedError

    def step_leaves_model(self, x: np.ndarray, x_new: np.ndarray) -> str | None:
        """Why the integration step ``x -> x_new`` cannot follow the model's flow (it
        crossed a set that no solution crosses: the step was too long for the state's
        speed there), or None. The closed loop stops there with the status "diverged"."""
        return None


class Bioreactor(Plant):
    """The bioreactor of Eq. 9; ``x = c = (c1, c2)``, control ``(u, feed)``."""

    name = "bioreactor"
    params_type = BioreactorParams
    state_dim = 2
    control_dim = 2
    phi_state_dim = 2
    kernel_code = 0

    def rhs(self, x, control):
        return bioreactor_rhs(x, control, self.params)

    def phi_state(self, x):
        return x

    def measured_signal(self, x):
        return x

    def measured_derivative(self, x, xdot):
        return xdot

    def step_leaves_model(self, x, x_new):
        # c1 = 0 is invariant (ċ1 has the factor c1), and near the pole c2 = 1 + β the
        # growth term drives c2 away from it on either side: a step across either is
        # the integrator's, not the model's (twin of the compiled loop's check)
        if (x[0] > 0.0) != (x_new[0] > 0.0):
            return CROSSED_C1
        pole = 1.0 + self.params.beta
        if (x[1] < pole) != (x_new[1] < pole):
            return crossed_pole(self.params.beta)
        return None


CROSSED_C1 = "the step crossed the line c1 = 0, which no solution of Eq. 9 crosses"


def crossed_pole(beta):
    """The message of a bioreactor step across its pole (both engines)."""
    return (f"the step crossed the pole c2 = 1 + beta = {1.0 + beta:g} of Eq. 9, which no "
            "solution crosses")


class Arm(Plant):
    """The 3-joint arm of Section 3.2; ``x = (θ, θ̇)``, control the joint torques (3,)."""

    name = "arm"
    params_type = ArmParams
    state_dim = 6
    control_dim = 3
    phi_state_dim = 3
    kernel_code = 1

    def rhs(self, x, control):
        theta, thetadot = x[:3], x[3:]
        thetaddot = arm_forward_dynamics(theta, thetadot, control, self.params)
        return np.concatenate([thetadot, thetaddot])

    def phi_state(self, x):
        return x[:3]

    def measured_signal(self, x):
        return x[3:]

    def measured_derivative(self, x, xdot):
        return xdot[3:]


PLANTS: dict[str, type[Plant]] = {"bioreactor": Bioreactor, "arm": Arm}


def make_plant(name_or_instance, params=None, **fields) -> Plant:
    """The front door for plants: a registry name, a :class:`Plant` subclass or an instance.

    Parameters
    ----------
    name_or_instance : str, Plant subclass or Plant
        ``"bioreactor"`` or ``"arm"`` (see :data:`PLANTS`), a user's subclass, or a ready
        plant (returned as is; then no parameters may be given).
    params : parameter dataclass, optional
        The physical parameters (default: the class's nominal parameters).
    **fields
        Instead of ``params``: individual parameter fields, e.g. ``make_plant("arm", M2=20.0)``.

    Returns
    -------
    Plant
    """
    if isinstance(name_or_instance, Plant):
        if params is not None or fields:
            raise ValueError("plant: parameters cannot be given together with a plant instance")
        return name_or_instance
    if isinstance(name_or_instance, str):
        try:
            cls = PLANTS[name_or_instance]
        except KeyError:
            raise ValueError(
                f"plant: unknown plant name {name_or_instance!r}; known: {sorted(PLANTS)}"
            ) from None
    elif isinstance(name_or_instance, type) and issubclass(name_or_instance, Plant):
        cls = name_or_instance
    else:
        raise TypeError(
            "plant must be a plant name, a Plant subclass or a Plant instance, "
            f"got {type(name_or_instance).__name__}"
        )
    if params is not None and fields:
        raise ValueError("plant: give either params or individual parameter fields, not both")
    if fields:
        params = cls.params_type(**fields)
    return cls(params)
