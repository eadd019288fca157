"""Sensors: the measured velocity argument of Φ̂ at a control tick (bioreactor ċ, arm θ̈).

Two models of what a sampled controller can know at tick ``k`` (time ``t_k = k T``):

``"exact"``
    The derivative at the sample instant under the control held during the last period,
    ``ẏ(t_k) = measured_derivative(x_k, F(x_k, u_{k−1}))``. It needs a model of the plant that
    a real controller does not have, so it is the idealised sensor.
``"finite_difference"``
    The difference of the last two samples of the measured signal ``y`` (bioreactor ``c``,
    arm ``θ̇``) over the control period, ``(y_k − y_{k−1}) / T``: the average derivative over
    the last period, so it lags the true value by about half a period (a whole sample behind
    the control that it is used to compute).

Which one to use is a design question, not a detail. With a long hold the exact sensor mixes
the new state with the old control: for an ideal Φ̂, ``Φ̂(c_k, ċ_meas) = u_{k−1}`` exactly, so
the first-order SDS integrator sees ``Φ̂(c_k, v(c_k)) − u_{k−1}``, the change of the
feed-forward over a whole period. In the bioreactor protocol (T = 0.5 s, Λ = 1) that feedback
makes even the ideal model oscillate and miss the set points by 10-20 %, while the
finite-difference sensor converges to < 0.02 %; at T = 0.01 s both converge.

Before the first tick there is no past: the first measurement is zero (the plant is taken to
be at rest before ``t = 0``, as in the arm experiment of the paper, θ̈(0) = 0), unless the
closed loop is given an ``initial_control``, in which case the exact sensor uses it.

Note on the SDS integrator (paper, Section 5): with the finite-difference sensor the arm's
integrator increment is ``Λ T M̂(θ_k)(a_k − θ̈_fd) = Λ M̂(θ_k)(T a_k − (θ̇_k − θ̇_{k−1}))``
because ``T θ̈_fd = Δθ̇`` exactly, so integrating before differencing needs no division by
``T``: the controller never has to differentiate the velocity. (In floating point the two
forms agree to round-off; this module keeps the division so that both sensors share one
interface.)

Noise: optional zero-mean Gaussian noise of standard deviation ``noise_std`` added to each
component, drawn from an explicit ``numpy.random.Generator``. The noise of a whole run is
drawn up front (:meth:`Sensor.draw_noise`), so the Python and the compiled loop see the same
numbers and a seed fixes the run.
"""

from __future__ import annotations

import numpy as np

from sim._checks import as_real

__all__ = ["SENSORS", "Sensor", "make_sensor"]

SENSOR_KINDS = {"exact": 0, "finite_difference": 1}


class Sensor:
    """A model of the measured velocity (ċ / θ̈) at the control ticks.

    Parameters
    ----------
    kind : {"exact", "finite_difference"}
    noise_std : float, default 0.0
        Standard deviation of additive Gaussian noise (same units as the measurement).
    rng : numpy.random.Generator, optional
        Required when ``noise_std > 0``.
    """

    def __init__(self, kind: str = "exact", noise_std: float = 0.0, rng=None):
        if kind not in SENSOR_KINDS:
            raise ValueError(f"sensor: unknown kind {kind!r}; known: {sorted(SENSOR_KINDS)}")
        self.kind = kind
        self.code = SENSOR_KINDS[kind]
        self.noise_std = as_real(noise_std, "noise_std", nonnegative=True)
        if self.noise_std > 0.0 and not isinstance(rng, np.random.Generator):
            raise TypeError("rng must be a numpy.random.Generator when noise_std > 0")
        self.rng = rng

    def __repr__(self):
        return f"Sensor({self.kind!r}, noise_std={self.noise_std})"

    def draw_noise(self, n_ticks: int, dim: int) -> np.ndarray | None:
        """The noise of a whole run, ndarray of shape (n_ticks, dim), or None without noise."""
        if self.noise_std == 0.0:
            return None
        return self.noise_std * self.rng.standard_normal((n_ticks, dim))

    def measure(self, plant, x, held_control, previous_signal, control_period, noise_row):
        """The measured q̇ of Φ̂ at a tick, ndarray of shape (plant.phi_state_dim,).

        Parameters
        ----------
        plant : Plant
        x : ndarray of shape (plant.state_dim,)
            State at the tick.
        held_control : ndarray or None
            The control held during the last period (None before the first).
        previous_signal : ndarray or None
            The measured signal ``y`` at the previous tick (None at the first).
        control_period : float
            T.
        noise_row : ndarray of shape (plant.phi_state_dim,) or None
        """
        if self.kind == "exact":
            if held_control is None:
                value = np.zeros(plant.phi_state_dim)
            else:
                value = plant.measured_derivative(x, plant.rhs(x, held_control))
        else:
            if previous_signal is None:
                value = np.zeros(plant.phi_state_dim)
            else:
                value = (plant.measured_signal(x) - previous_signal) / control_period
        return value if noise_row is None else value + noise_row


SENSORS = tuple(SENSOR_KINDS)


def make_sensor(sensor) -> Sensor:
    """A :class:`Sensor` from a kind name or a ready sensor."""
    if isinstance(sensor, Sensor):
        return sensor
    if isinstance(sensor, str):
        return Sensor(sensor)
    raise TypeError(f"sensor must be a Sensor or one of {SENSORS}, got {type(sensor).__name__}")
