"""The O(1/Λ) claim of Section 2: the eventual tracking error of SDS shrinks like 1/Λ.

A task with *persistent* tracking is needed — at a fixed set point the integrator removes a
constant model error completely and the error goes to zero for every Λ. Here the bioreactor
follows a moving set point: the speed field :class:`OrbitSpeedField` has a stable limit cycle,
a circle of relative radius ρ0 around ``c*`` traversed at angular speed ω,

    z = (c − c*)/c*,   ż = λ (ρ0 − |z|) z/|z| + ω J z,   v(c) = c* ⊙ ż,

with ``J`` the rotation by 90°, so the plant must keep moving and the needed control keeps
changing. The model is the imperfect one of Section 3.1 (γ̂ = 1.1 γ). For first-order SDS
with ``Â = A`` (γ enters only the drift, Eq. 9), the error obeys
``d/dt (A e) = ḋ − Λ A e`` with ``d = b − b̂`` evaluated along the motion, so once Λ dominates
the rates of the motion ``A e ≈ ḋ/Λ``: the eventual error is O(1/Λ).

Measured: the RMS over the last full revolution of ``‖(v(c) − ċ)/c*‖`` (ċ from the recorded
Euler steps, i.e. the true derivative, not the controller's lagging estimate), for a range of
Λ; the slope of log error against log Λ is fitted by least squares.

Two effects bend the line away from −1, and set the tolerance of the test: at small Λ the
rates of the motion (ω = 0.2, λ = 0.3 1/s) are not negligible (error ∝ 1/(Λ + O(ω, λ))); at
large Λ the sampled loop adds an error of the order of the control period times the rate of
change of v. With Λ from 2 to 32 and T = h = 2 ms (5 ms in the quick version) both stay
below a few per cent of the slope: the fitted slopes are about −0.97 (−0.95 quick).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import sim

__all__ = ["LambdaSweep", "LambdaSweepSettings", "OrbitSpeedField", "run_lambda_sweep",
           "tracking_error_for_gain"]


class OrbitSpeedField:
    """A bioreactor speed field whose attractor is a circle around ``center`` (relative units).

    Parameters
    ----------
    center : array_like of shape (2,)
        ``c*``.
    radius : float
        ρ0, relative to ``c*`` (0.05: ±5 %).
    angular_speed : float
        ω in rad/s.
    gain : float
        λ, the rate of attraction to the circle in 1/s.
    """

    def __init__(self, center, radius: float, angular_speed: float, gain: float):
        self.center = np.asarray(center, dtype=float)
        if self.center.shape != (2,) or not np.all(self.center > 0):
            raise ValueError(f"center must be 2 positive numbers, got {center!r}")
        for name, value in (("radius", radius), ("angular_speed", angular_speed),
                            ("gain", gain)):
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")
        self.radius = float(radius)
        self.angular_speed = float(angular_speed)
        self.gain = float(gain)

    def __repr__(self):
        return (f"OrbitSpeedField(center={self.center.tolist()}, radius={self.radius}, "
                f"angular_speed={self.angular_speed}, gain={self.gain})")

    def __call__(self, c) -> np.ndarray:
        """v(c), ndarray of shape (2,)."""
        z = (np.asarray(c, dtype=float) - self.center) / self.center
        r = max(float(np.hypot(z[0], z[1])), 1e-12)
        radial = self.gain * (self.radius - r) / r
        zdot = np.array([radial * z[0] - self.angular_speed * z[1],
                         radial * z[1] + self.angular_speed * z[0]])
        return self.center * zdot


@dataclass(frozen=True)
class LambdaSweepSettings:
    """The sweep's numbers (see the module docstring)."""

    gains: tuple = (2.0, 4.0, 8.0, 16.0, 32.0)
    step: float = 0.002
    duration: float = 70.0
    center: tuple = (0.1287, 0.8688)
    radius: float = 0.05
    angular_speed: float = 0.2
    attraction: float = 0.3
    model_gamma_factor: float = 1.1
    sensor: str = "finite_difference"

    @classmethod
    def quick(cls) -> LambdaSweepSettings:
        """5 ms steps and 50 s (one revolution of 31 s after ~19 s of transient)."""
        return cls(step=0.005, duration=50.0)

    def as_dict(self) -> dict:
        return {"gains": list(self.gains), "step": self.step, "control_period": self.step,
                "duration": self.duration, "center": list(self.center),
                "radius": self.radius, "angular_speed": self.angular_speed,
                "attraction": self.attraction, "model_gamma_factor": self.model_gamma_factor,
                "sensor": self.sensor, "plant": "bioreactor", "controller": "first_order_sds"}


def tracking_error_for_gain(feedback_gain: float, settings: LambdaSweepSettings):
    """Run one Λ; return ``(rms_error, max_error, result)`` over the last revolution."""
    params = sim.BioreactorParams()
    field = OrbitSpeedField(settings.center, settings.radius, settings.angular_speed,
                            settings.attraction)
    model = sim.BioreactorPhiHat(params.replace(gamma=params.gamma
                                                * settings.model_gamma_factor))
    controller = sim.FirstOrderSDS(model, field, feedback_gain)
    center = np.asarray(settings.center)
    start = center * (1.0 + np.array([settings.radius, 0.0]))  # on the circle
    result = sim.simulate(sim.Bioreactor(params), controller, start, settings.duration,
                          step=settings.step, control_period=settings.step,
                          sensor=settings.sensor)
    if result.status != "completed":
        return np.inf, np.inf, result
    cdot = np.diff(result.state, axis=0) / settings.step  # Euler: the exact ċ of each step
    v = np.array([field(c) for c in result.state[:-1]])
    error = np.linalg.norm((v - cdot) / center, axis=1)
    period = 2.0 * np.pi / settings.angular_speed
    window = result.t[:-1] >= result.t[-1] - period
    return (float(np.sqrt(np.mean(error[window] ** 2))), float(error[window].max()), result)


@dataclass
class LambdaSweep:
    """Eventual tracking error against Λ, with the fitted log-log slope."""

    settings: LambdaSweepSettings
    gains: np.ndarray
    rms_error: np.ndarray
    max_error: np.ndarray
    slope: float
    intercept: float

    def to_json(self) -> dict:
        return {"settings": self.settings.as_dict(), "feedback_gains": self.gains.tolist(),
                "rms_error": self.rms_error.tolist(), "max_error": self.max_error.tolist(),
                "fitted_slope": self.slope, "fitted_intercept": self.intercept,
                "expected_slope": -1.0}


def run_lambda_sweep(quick: bool = False, settings: LambdaSweepSettings | None = None,
                     progress: bool = False) -> LambdaSweep:
    """Run the sweep (``quick``: :meth:`LambdaSweepSettings.quick`).

    ``progress`` shows a tqdm bar over the gains (only on a terminal).
    """
    if settings is None:
        settings = LambdaSweepSettings.quick() if quick else LambdaSweepSettings()
    gains = np.asarray(settings.gains, dtype=float)
    rms, peak = [], []
    iterator = gains
    if progress:
        import sys

        from tqdm import tqdm

        iterator = tqdm(gains, desc="Λ sweep", unit="run", disable=not sys.stderr.isatty())
    for gain in iterator:
        r, m, _ = tracking_error_for_gain(gain, settings)
        rms.append(r)
        peak.append(m)
    rms, peak = np.array(rms), np.array(peak)
    finite = np.isfinite(rms)
    if finite.sum() >= 2:
        slope, intercept = np.polyfit(np.log(gains[finite]), np.log(rms[finite]), 1)
    else:
        slope, intercept = np.nan, np.nan
    return LambdaSweep(settings, gains, rms, peak, float(slope), float(intercept))
