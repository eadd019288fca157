"""Sampled controllers: SDS (Eqs. 3-4, Thm 2.3, Thm 2.4, the arm form), computed torque,
feed-forward only, constant control.

All run at the control period ``T``: at each control tick the loop hands the controller the
plant state ``x`` and the measured velocity ``q̇_meas`` (bioreactor ċ, arm θ̈; see
:mod:`sim._sensors`), the controller returns the control held until the next tick. The SDS
integrator of Eq. 4 is stepped by explicit Euler,

    w_{k+1} = w_k + Λ T (Φ̂(q_k, v(x_k)) − Φ̂(q_k, q̇_meas,k)),

and ``u_k`` uses ``w_k`` (the integrator state at the tick, before its update).

The base class :class:`Controller` owns the integrator state ``w``, the saturation and the
bookkeeping; subclasses fill :meth:`Controller._step_impl`. The compiled loop runs a
controller whose :meth:`Controller._kernel_spec` is not ``None`` (and whose Φ̂ and speed field
have kernels); everything else runs in the Python loop, so a learned Φ̂ (a pure-Python
:class:`~sim._protocol.PhiHat`) plugs into every controller.
"""

from __future__ import annotations

import numpy as np

from sim._checks import as_real, as_vector
from sim._protocol import PhiHat
from sim._speed_fields import ArmAccelerationField, LinearSpeedField, PDAccelerationField

__all__ = [
    "CONTROLLERS",
    "AnyOrderSDS",
    "ArmSDS",
    "ComputedTorque",
    "ConstantControl",
    "Controller",
    "FeedForwardOnly",
    "FirstOrderSDS",
    "GenericSDS",
    "make_controller",
]

# Small integer codes of the control laws in the compiled loop (sim._compiled_loop).
LAW_FIRST_ORDER = 0  # u = Φ̂(q, v) + w,                 w += ΛT (Φ̂(q, v) − Φ̂(q, q̇))
LAW_DIFFERENCE = 1  # u = λf (Φ̂(q, v) − Φ̂(q, q̇)) + w,  w += ΛT (Φ̂(q, v) − Φ̂(q, q̇))
LAW_FEEDFORWARD = 2  # u = λf Φ̂(q, v)
LAW_CONSTANT = 3  # u = constant


def _check_phi_hat(phi_hat):
    if not isinstance(phi_hat, PhiHat):
        raise TypeError(
            "phi_hat must satisfy the PhiHat protocol (state_dim, control_dim, A_hat, b_hat, "
            f"__call__), got {type(phi_hat).__name__}"
        )
    return phi_hat


def _check_callable(value, name):
    if not callable(value):
        raise TypeError(f"{name} must be callable, got {type(value).__name__}")
    return value


def _check_bounds(control_bounds):
    if control_bounds is None:
        return None
    try:
        lower, upper = control_bounds
    except (TypeError, ValueError):
        raise ValueError("control_bounds must be a pair (lower, upper)") from None
    lower = np.atleast_1d(np.asarray(lower, dtype=float))
    upper = np.atleast_1d(np.asarray(upper, dtype=float))
    if lower.ndim != 1 or upper.ndim != 1 or lower.shape != upper.shape:
        raise ValueError(
            f"control_bounds: lower and upper must be vectors of one shape, got "
            f"{lower.shape} and {upper.shape}"
        )
    if np.any(np.isnan(lower)) or np.any(np.isnan(upper)) or np.any(lower > upper):
        raise ValueError("control_bounds must satisfy lower <= upper (no NaN)")
    return lower, upper


class Controller:
    """Base of the sampled controllers: integrator state, saturation, bookkeeping.

    Parameters
    ----------
    control_bounds : (lower, upper), optional
        Saturation of each control component; ``None`` (default) for no saturation.

    Attributes
    ----------
    w : ndarray of shape (control_dim,)
        The SDS integrator state (zero for controllers without one).
    last_integrator : ndarray of shape (control_dim,)
        The ``w`` that entered the last control (before its update).
    """

    name = ""
    phi_hat = None
    speed_field = None

    def __init__(self, *, control_bounds=None, initial_integrator=None):
        self.control_bounds = _check_bounds(control_bounds)
        self.initial_integrator = (
            None if initial_integrator is None
            else as_vector(initial_integrator, "initial_integrator")
        )
        self.w = None
        self.control_period = None
        self.plant = None

    # -- dimensions -----------------------------------------------------------------------
    @property
    def control_dim(self) -> int:
        return self.phi_hat.control_dim

    @property
    def error_dim(self) -> int:
        """Dimension of the recorded tracking error v − q̇_meas (0: none)."""
        return self.phi_hat.state_dim

    # -- loop interface -------------------------------------------------------------------
    def reset(self, plant, control_period: float) -> None:
        """Prepare a run on ``plant`` at control period ``T``: check dimensions, zero ``w``."""
        if self.phi_hat is not None:
            if self.phi_hat.state_dim != plant.phi_state_dim:
                raise ValueError(
                    f"phi_hat: state_dim {self.phi_hat.state_dim} does not match the "
                    f"{plant.name} plant's q of dimension {plant.phi_state_dim}"
                )
        if self.control_dim != plant.control_dim:
            raise ValueError(
                f"controller: control_dim {self.control_dim} does not match the "
                f"{plant.name} plant's control_dim {plant.control_dim}"
            )
        if self.control_bounds is not None and self.control_bounds[0].shape not in (
            (1,), (plant.control_dim,)
        ):
            raise ValueError(
                f"control_bounds must have shape ({plant.control_dim},) per side, got "
                f"{self.control_bounds[0].shape}"
            )
        m = plant.control_dim
        if self.initial_integrator is None:
            self.w = np.zeros(m)
        else:
            if self.initial_integrator.shape != (m,):
                raise ValueError(
                    f"initial_integrator must have shape ({m},), got "
                    f"{self.initial_integrator.shape}"
                )
            self.w = self.initial_integrator.copy()
        self.last_integrator = self.w.copy()
        self.control_period = float(control_period)
        self.plant = plant

    def step(self, x: np.ndarray, qdot_measured: np.ndarray):
        """One control tick.

        Parameters
        ----------
        x : ndarray of shape (plant.state_dim,)
            The plant state at the tick.
        qdot_measured : ndarray of shape (phi_state_dim,)
            The measured velocity argument of Φ̂ (ċ or θ̈).

        Returns
        -------
        control : ndarray of shape (control_dim,)
        tracking_error : ndarray of shape (error_dim,)
            ``v(x) − q̇_meas`` as this controller defines ``v``.
        """
        self.last_integrator = self.w.copy()
        q = self.plant.phi_state(x)
        control, error = self._step_impl(x, q, qdot_measured)
        control = np.asarray(control, dtype=float)
        if self.control_bounds is not None:
            control = np.clip(control, self.control_bounds[0], self.control_bounds[1])
        return control, error

    def _step_impl(self, x, q, qdot_measured):
        """Return ``(control, tracking_error)`` and update ``self.w``; filled by subclasses."""
        raise NotImplementedError

    def _integrate(self, difference):
        """Explicit Euler step of Eq. 4: ``w += Λ T (Φ̂(q, v) − Φ̂(q, q̇))``."""
        self.w = self.w + self.feedback_gain * self.control_period * difference

    def _kernel_spec(self):
        """``(law code, feedback_gain Λ, feedforward_gain λf)`` for the compiled loop, or None."""
        return None


class GenericSDS(Controller):
    """Generic SDS, Eqs. 3-4: ``u = u_f(q, v(x)) + w``, ``ẇ = Λ (Φ̂(q, v) − Φ̂(q, q̇))``.

    Parameters
    ----------
    phi_hat : PhiHat
        The inverse-dynamics estimate Φ̂.
    speed_field : callable x -> ndarray of shape (phi_hat.state_dim,)
        The speed field v (see :mod:`sim._speed_fields`).
    feedforward : callable (q, v) -> ndarray of shape (control_dim,)
        The feed-forward controller u_f; it must not use q̇ (condition 1 of Thm 2.2).
    feedback_gain : float
        Λ > 0.
    """

    name = "generic_sds"

    def __init__(self, phi_hat, speed_field, feedforward, feedback_gain: float, *,
                 control_bounds=None, initial_integrator=None):
        super().__init__(control_bounds=control_bounds, initial_integrator=initial_integrator)
        self.phi_hat = _check_phi_hat(phi_hat)
        self.speed_field = _check_callable(speed_field, "speed_field")
        self.feedforward = _check_callable(feedforward, "feedforward")
        self.feedback_gain = as_real(feedback_gain, "feedback_gain", positive=True)

    def _step_impl(self, x, q, qdot_measured):
        v = self.speed_field(x)
        control = self.feedforward(q, v) + self.w
        self._integrate(self.phi_hat(q, v) - self.phi_hat(q, qdot_measured))
        return control, v - qdot_measured

    def _kernel_spec(self):
        if self.feedforward is self.phi_hat:
            return LAW_FIRST_ORDER, self.feedback_gain, 1.0
        return None


class FirstOrderSDS(GenericSDS):
    """First-order SDS (Thm 2.3, Eq. 7, Fig. 2): ``u = Φ̂(q, v(x)) + w``.

    Parameters
    ----------
    phi_hat : PhiHat
    speed_field : callable x -> v
    feedback_gain : float, default 1.0
        Λ > 0 (the bioreactor experiment: Λ = 1).
    """

    name = "first_order_sds"

    def __init__(self, phi_hat, speed_field, feedback_gain: float = 1.0, *,
                 control_bounds=None, initial_integrator=None):
        phi_hat = _check_phi_hat(phi_hat)
        super().__init__(phi_hat, speed_field, phi_hat, feedback_gain,
                         control_bounds=control_bounds, initial_integrator=initial_integrator)

    def _step_impl(self, x, q, qdot_measured):
        v = self.speed_field(x)
        feedforward = self.phi_hat(q, v)
        control = feedforward + self.w
        self._integrate(feedforward - self.phi_hat(q, qdot_measured))
        return control, v - qdot_measured


class AnyOrderSDS(Controller):
    """Any-order SDS (Thm 2.4, Fig. 3): ``u = λf (Φ̂(q, v) − Φ̂(q, q̇)) + w``, λf = 1.

    The feed-forward part is the same difference that feeds the integrator, so no estimate
    of ``b`` is needed (it cancels).

    Parameters
    ----------
    phi_hat : PhiHat
    speed_field : callable x -> v
    feedback_gain : float
        Λ > 0.
    """

    name = "any_order_sds"
    feedforward_gain = 1.0

    def __init__(self, phi_hat, speed_field, feedback_gain: float, *,
                 control_bounds=None, initial_integrator=None):
        super().__init__(control_bounds=control_bounds, initial_integrator=initial_integrator)
        self.phi_hat = _check_phi_hat(phi_hat)
        self.speed_field = _check_callable(speed_field, "speed_field")
        self.feedback_gain = as_real(feedback_gain, "feedback_gain", positive=True)

    def _step_impl(self, x, q, qdot_measured):
        v = self.speed_field(x)
        difference = self.phi_hat(q, v) - self.phi_hat(q, qdot_measured)
        control = self.feedforward_gain * difference + self.w
        self._integrate(difference)
        return control, v - qdot_measured

    def _kernel_spec(self):
        return LAW_DIFFERENCE, self.feedback_gain, self.feedforward_gain


class ArmSDS(AnyOrderSDS):
    """The arm form of SDS with the simplified inverse dynamics Ψ̂0 (Section 3.2).

    ``s(θ) = λp (θd − θ)`` (or a given configuration-space speed field), ``a = kv (s − θ̇)``,
    ``v = Ψ̂0(θ, a) − Ψ̂0(θ, θ̈_meas) = M̂(θ)(a − θ̈)``, ``u = λf v + w``, ``ẇ = Λ v``.

    Parameters
    ----------
    phi_hat : PhiHat
        Ψ̂0 (e.g. :class:`~sim._analytic.ArmPhiHat`, or a learned PDA map).
    target : array_like of shape (3,)
        θd.
    position_gain : float, default 2.0
        λp > 0 (the paper: 8).
    feedforward_gain : float, default 0.5
        λf > 0 (the paper: 0.3).
    feedback_gain : float, default 20.0
        Λ > 0 (the paper: 0.3).
    velocity_gain : float, default 8.0
        kv > 0 of the acceleration field (the paper: 1).

    The defaults are the project gains of :data:`sim.experiments.GAINS`: on the physically
    consistent arm the paper's gains let the arm fall (see ``pda-net reproduce arm``).
    speed_field : callable θ -> s(θ), optional
        A configuration-space speed field replacing ``λp (θd − θ)`` (e.g. a planner's).
    """

    name = "arm_sds"

    def __init__(self, phi_hat, target, position_gain: float = 2.0,
                 feedforward_gain: float = 0.5, feedback_gain: float = 20.0,
                 velocity_gain: float = 8.0, speed_field=None, *,
                 control_bounds=None, initial_integrator=None):
        self.target = as_vector(target, "target")
        self.position_gain = as_real(position_gain, "position_gain", positive=True)
        self.velocity_gain = as_real(velocity_gain, "velocity_gain", positive=True)
        if speed_field is None:
            configuration_field = LinearSpeedField(self.target, self.position_gain)
        else:
            configuration_field = _check_callable(speed_field, "speed_field")
        field = ArmAccelerationField(configuration_field, self.velocity_gain)
        super().__init__(phi_hat, field, feedback_gain,
                         control_bounds=control_bounds, initial_integrator=initial_integrator)
        self.feedforward_gain = as_real(feedforward_gain, "feedforward_gain", positive=True)


class FeedForwardOnly(Controller):
    """Feed-forward only: ``u = λf Φ̂(q, v(x))`` (λf = 1), no dynamic feedback.

    Bioreactor: ``u = Φ̂(c, v(c))``; arm (with an acceleration field): ``u = Ψ̂0(θ, a)``.
    """

    name = "feedforward_only"
    feedforward_gain = 1.0

    def __init__(self, phi_hat, speed_field, *, control_bounds=None):
        super().__init__(control_bounds=control_bounds)
        self.phi_hat = _check_phi_hat(phi_hat)
        self.speed_field = _check_callable(speed_field, "speed_field")

    def _step_impl(self, x, q, qdot_measured):
        v = self.speed_field(x)
        return self.feedforward_gain * self.phi_hat(q, v), v - qdot_measured

    def _kernel_spec(self):
        return LAW_FEEDFORWARD, 0.0, self.feedforward_gain


class ComputedTorque(FeedForwardOnly):
    """Non-adaptive computed torque: ``u = λf Ψ̂0(θ, kv (0 − θ̇) + kp (θd − θ))``.

    Parameters
    ----------
    phi_hat : PhiHat
        Ψ̂0.
    target : array_like of shape (3,)
        θd (θ̇d = θ̈d = 0).
    position_gain : float
        kp > 0 (the paper: kp = λp = 8).
    velocity_gain : float, default 1.0
        kv > 0 (the paper: 1).
    feedforward_gain : float, default 1.0
        λf > 0 (the paper: λf < 1, an underestimated model).
    """

    name = "computed_torque"

    def __init__(self, phi_hat, target, position_gain: float = 8.0,
                 velocity_gain: float = 1.0, feedforward_gain: float = 1.0, *,
                 control_bounds=None):
        self.target = as_vector(target, "target")
        field = PDAccelerationField(self.target, position_gain, velocity_gain)
        super().__init__(phi_hat, field, control_bounds=control_bounds)
        self.position_gain = field.position_gain
        self.velocity_gain = field.velocity_gain
        self.feedforward_gain = as_real(feedforward_gain, "feedforward_gain", positive=True)


class ConstantControl(Controller):
    """A constant control (open loop; zeros for "no control").

    Parameters
    ----------
    control : array_like of shape (control_dim,)
    """

    name = "constant"

    def __init__(self, control, *, control_bounds=None):
        super().__init__(control_bounds=control_bounds)
        self.control = as_vector(control, "control")

    @property
    def control_dim(self) -> int:
        return self.control.shape[0]

    @property
    def error_dim(self) -> int:
        return 0

    def _step_impl(self, x, q, qdot_measured):
        return self.control.copy(), np.zeros(0)

    def _kernel_spec(self):
        return LAW_CONSTANT, 0.0, 0.0


CONTROLLERS: dict[str, type[Controller]] = {
    "generic_sds": GenericSDS,
    "first_order_sds": FirstOrderSDS,
    "any_order_sds": AnyOrderSDS,
    "arm_sds": ArmSDS,
    "computed_torque": ComputedTorque,
    "feedforward_only": FeedForwardOnly,
    "constant": ConstantControl,
}


def make_controller(name_or_instance, *args, **kwargs) -> Controller:
    """The front door for controllers: a name of :data:`CONTROLLERS`, a subclass or an instance.

    ``make_controller("arm_sds", phi_hat, target, position_gain=8.0)`` is
    ``ArmSDS(phi_hat, target, position_gain=8.0)``.
    """
    if isinstance(name_or_instance, Controller):
        if args or kwargs:
            raise ValueError("controller: arguments cannot be given with a controller instance")
        return name_or_instance
    if isinstance(name_or_instance, str):
        try:
            cls = CONTROLLERS[name_or_instance]
        except KeyError:
            raise ValueError(
                f"controller: unknown controller name {name_or_instance!r}; known: "
                f"{sorted(CONTROLLERS)}"
            ) from None
    elif isinstance(name_or_instance, type) and issubclass(name_or_instance, Controller):
        cls = name_or_instance
    else:
        raise TypeError(
            "controller must be a controller name, a Controller subclass or an instance, "
            f"got {type(name_or_instance).__name__}"
        )
    return cls(*args, **kwargs)
