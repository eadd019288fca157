"""The result object of a closed-loop run."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["SimulationResult"]

_ARRAYS = ("t", "state", "control", "integrator", "tracking_error")
STATUSES = ("completed", "reached", "diverged")


@dataclass
class SimulationResult:
    """A recorded closed-loop trajectory.

    Rows are the recorded instants (every ``record_every`` integration steps, plus the last
    finite state). No array holds a NaN: a diverging run stops before the offending state.

    Attributes
    ----------
    t : ndarray of shape (n_records,)
        Times in s.
    state : ndarray of shape (n_records, state_dim)
        Plant state ``x`` at ``t``.
    control : ndarray of shape (n_records, control_dim)
        The control held from ``t`` on (computed at the latest control tick).
    integrator : ndarray of shape (n_records, control_dim)
        The SDS integrator ``w`` that entered that control (zeros without an integrator).
    tracking_error : ndarray of shape (n_records, error_dim)
        ``v(x) − q̇_meas`` at the latest control tick, as the controller defines v
        (bioreactor: desired minus measured ċ; arm: desired minus measured θ̈).
    status : {"completed", "reached", "diverged"}
    message : str
    n_steps : int
        Integration steps taken.
    t_final : float
        Time at which the run ended (for "diverged": when the divergence was detected).
    engine : {"python", "compiled"}
    info : dict
        Extra data; ``"python_engine_reason"`` says why a run took the Python engine.
    """

    t: np.ndarray
    state: np.ndarray
    control: np.ndarray
    integrator: np.ndarray
    tracking_error: np.ndarray
    status: str
    message: str
    n_steps: int
    t_final: float
    engine: str = "python"
    info: dict = field(default_factory=dict)

    @property
    def success(self) -> bool:
        """True unless the run diverged."""
        return self.status != "diverged"

    def __repr__(self):
        return (f"SimulationResult(status={self.status!r}, t_final={self.t_final:.6g}, "
                f"n_steps={self.n_steps}, n_records={self.t.shape[0]}, engine={self.engine!r})")

    def plot(self, **kwargs):
        """Plot state, control and tracking error against time (see :func:`plot_result`)."""
        from sim._plotting import plot_result

        return plot_result(self, **kwargs)

    def to_dict(self) -> dict:
        """Plain-Python form (lists and scalars) of the arrays and the scalars."""
        out = {name: getattr(self, name).tolist() for name in _ARRAYS}
        out.update(status=self.status, message=self.message, n_steps=int(self.n_steps),
                   t_final=float(self.t_final), engine=self.engine)
        return out

    def save(self, path) -> Path:
        """Write the run to ``.npz`` (no pickles) or ``.json``, chosen by the suffix."""
        path = Path(path)
        if path.suffix == ".npz":
            np.savez(path, **{name: getattr(self, name) for name in _ARRAYS},
                     status=np.array(self.status), message=np.array(self.message),
                     n_steps=np.array(self.n_steps), t_final=np.array(self.t_final),
                     engine=np.array(self.engine))
        elif path.suffix == ".json":
            path.write_text(json.dumps(self.to_dict()))
        else:
            raise ValueError(f"path must end in .npz or .json, got {path.name!r}")
        return path

    @classmethod
    def load(cls, path) -> SimulationResult:
        """Read a run written by :meth:`save`, validating the fields."""
        path = Path(path)
        if path.suffix == ".npz":
            with np.load(path, allow_pickle=False) as data:
                raw = {name: data[name] for name in data.files}
            scalars = {k: raw[k].item() for k in ("status", "message", "n_steps", "t_final",
                                                  "engine") if k in raw}
        elif path.suffix == ".json":
            raw = json.loads(path.read_text())
            scalars = {k: raw[k] for k in ("status", "message", "n_steps", "t_final", "engine")
                       if k in raw}
        else:
            raise ValueError(f"path must end in .npz or .json, got {path.name!r}")
        missing = [k for k in (*_ARRAYS, "status", "message", "n_steps", "t_final")
                   if k not in raw]
        if missing:
            raise ValueError(f"path: {path.name} lacks the fields {missing}")
        arrays = {name: np.asarray(raw[name], dtype=float) for name in _ARRAYS}
        n = arrays["t"].shape[0]
        for name in _ARRAYS[1:]:
            arr = arrays[name]
            if arr.ndim == 1 and arr.size == 0:
                arr = arr.reshape(n, 0)
            if arr.ndim != 2 or arr.shape[0] != n:
                raise ValueError(f"path: {name} has shape {arr.shape}, expected ({n}, k)")
            arrays[name] = arr
        if scalars["status"] not in STATUSES:
            raise ValueError(f"path: unknown status {scalars['status']!r}")
        return cls(**arrays, status=str(scalars["status"]), message=str(scalars["message"]),
                   n_steps=int(scalars["n_steps"]), t_final=float(scalars["t_final"]),
                   engine=str(scalars.get("engine", "python")))
