"""Speed fields: the desired "velocity" v as a function of the plant state.

The SDS controllers of :mod:`sim._controllers` call ``speed_field(x)`` with the plant state
``x`` and expect the desired value of the velocity argument of Φ̂:

* bioreactor (first order, ``x = c``): the desired ``ċ``, e.g. ``v(c) = λ (c* − c)``
  (:class:`LinearSpeedField`);
* arm (``x = (θ, θ̇)``, Φ̂ = Ψ̂0): the desired acceleration. The paper's speed field over the
  state space is ``v(q) = [s(θ), a(θ, θ̇)]`` (Section 3.2); since ``A = [0, M]`` only the
  acceleration part ``a`` enters Φ̂, so the field returns ``a = kv (s(θ) − θ̇)``
  (:class:`ArmAccelerationField`, ``kv = 1`` in the paper).

Any callable ``x -> v`` works in the Python loop (a planner's field, say); the classes here
also carry a ``kernel_code`` so the compiled loop can evaluate them.
"""

from __future__ import annotations

import numpy as np

from sim._checks import as_real, as_vector

__all__ = ["ArmAccelerationField", "LinearSpeedField", "PDAccelerationField"]


class LinearSpeedField:
    """v(q) = gain (target − q): exponential approach to ``target`` at rate ``gain``.

    Parameters
    ----------
    target : array_like of shape (n,)
        The set point (bioreactor ``c*``, arm ``θd``).
    gain : float
        λ > 0 in 1/s (bioreactor: λ = 0.3; arm: λp).
    """

    kernel_code = 0

    def __init__(self, target, gain: float):
        self.target = as_vector(target, "target")
        self.gain = as_real(gain, "gain", positive=True)

    def __repr__(self):
        return f"LinearSpeedField(target={self.target.tolist()}, gain={self.gain})"

    def __call__(self, q) -> np.ndarray:
        """v(q), ndarray of shape (n,)."""
        return self.gain * (self.target - np.asarray(q, dtype=float))


class ArmAccelerationField:
    """a(θ, θ̇) = kv (s(θ) − θ̇): the acceleration field of a configuration speed field s.

    Parameters
    ----------
    configuration_field : callable θ -> ndarray of shape (3,)
        The configuration-space speed field s(θ) (e.g. ``LinearSpeedField(θd, λp)``).
    velocity_gain : float, default 1.0
        kv > 0 in 1/s; the paper's ``a = s − θ̇`` is kv = 1. A smaller kv is a gentler field.
    """

    def __init__(self, configuration_field, velocity_gain: float = 1.0):
        if not callable(configuration_field):
            raise TypeError("configuration_field must be callable θ -> s(θ)")
        self.configuration_field = configuration_field
        self.velocity_gain = as_real(velocity_gain, "velocity_gain", positive=True)
        # Compiled only when s is the linear field (its parameters are then known arrays).
        self.kernel_code = 1 if type(configuration_field) is LinearSpeedField else None

    def __repr__(self):
        return (f"ArmAccelerationField({self.configuration_field!r}, "
                f"velocity_gain={self.velocity_gain})")

    def __call__(self, x) -> np.ndarray:
        """a(θ, θ̇) for ``x = (θ, θ̇)``, ndarray of shape (3,)."""
        x = np.asarray(x, dtype=float)
        return self.velocity_gain * (self.configuration_field(x[:3]) - x[3:])


class PDAccelerationField:
    """a(θ, θ̇) = kp (θd − θ) + kv (0 − θ̇): the reference acceleration of computed torque.

    Parameters
    ----------
    target : array_like of shape (3,)
        θd (with θ̇d = θ̈d = 0).
    position_gain : float
        kp > 0 in 1/s² (the paper: kp = λp).
    velocity_gain : float, default 1.0
        kv > 0 in 1/s (the paper: kv = 1).
    """

    kernel_code = 2

    def __init__(self, target, position_gain: float, velocity_gain: float = 1.0):
        self.target = as_vector(target, "target")
        self.position_gain = as_real(position_gain, "position_gain", positive=True)
        self.velocity_gain = as_real(velocity_gain, "velocity_gain", positive=True)

    def __repr__(self):
        return (f"PDAccelerationField(target={self.target.tolist()}, "
                f"position_gain={self.position_gain}, velocity_gain={self.velocity_gain})")

    def __call__(self, x) -> np.ndarray:
        """a(θ, θ̇) for ``x = (θ, θ̇)``, ndarray of shape (3,)."""
        x = np.asarray(x, dtype=float)
        n = self.target.shape[0]
        return self.position_gain * (self.target - x[:n]) - self.velocity_gain * x[n:]
