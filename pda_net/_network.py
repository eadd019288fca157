"""The whole network of Fig. 9: geometry layer, lateral connections and the PDA map.

Learning follows the order in which the layers can learn from what the plant senses and does:

1. *development* (the first ``geometry_samples`` exploration samples): the geometry layer
   self-organises by winner-takes-all competition on the positions, and the lateral
   connections learn concurrently by competitive Hebbian learning (winner and runner-up);
2. then the graph is fixed, the interneurons of its directed connections exist, and every
   further sample teaches the PDA map's interneuron → control connections (the delta rule of
   :mod:`pda_net._pda_map`).

Keeping the graph fixed while the PDA map learns means the interneurons the control
connections start from do not appear and disappear under it; it also makes the result
independent of how the exploration stream is cut into batches.
"""

from __future__ import annotations

import numbers

import numpy as np

from pda_net._pda_map import PDAMap, _as_matrix

__all__ = ["PDANetwork"]

_PHASES = ("geometry", "pda")


class PDANetwork:
    """Geometry layer + lateral connections + PDA map, learned from exploration.

    Parameters
    ----------
    n_nodes : int, default 100
        Neurons of the geometry-discretising layer.
    geometry_samples : int or None, default None
        Length of the development phase; None means ``60 * n_nodes`` (the geometry layer's
        learning rate decays over ``50 * n_nodes`` samples by default, then ten more wins
        per node at the final rate settle the lateral connections' ages).
    geometry_params : dict or None
        Extra keyword arguments of :class:`~pda_net.GeometryLayer` (``random_state`` is
        taken from this network's).
    lateral_params : dict or None
        Keyword arguments of :class:`~pda_net.LateralConnections`.
    pda_params : dict or None
        Keyword arguments of :class:`~pda_net.PDAMap`.
    random_state : int or None
        Seed of the geometry layer (initialisation and re-seeding of dead units).

    Attributes
    ----------
    geometry_ : GeometryLayer
    lateral_ : LateralConnections
    pda_ : PDAMap
        Exists once the development phase is over.
    n_samples_seen_ : int
    phase_ : {"geometry", "pda"}
    """

    def __init__(self, n_nodes=100, *, geometry_samples=None, geometry_params=None,
                 lateral_params=None, pda_params=None, random_state=None):
        self.n_nodes = n_nodes
        self.geometry_samples = geometry_samples
        self.geometry_params = geometry_params
        self.lateral_params = lateral_params
        self.pda_params = pda_params
        self.random_state = random_state

    def get_params(self):
        """Hyperparameters (JSON-serialisable when the dicts are)."""
        return {
            "n_nodes": self.n_nodes,
            "geometry_samples": self.geometry_samples,
            "geometry_params": self.geometry_params,
            "lateral_params": self.lateral_params,
            "pda_params": self.pda_params,
            "random_state": self.random_state,
        }

    # -- set-up ----------------------------------------------------------------------
    def _check_hyperparameters(self):
        if isinstance(self.n_nodes, bool) or not isinstance(self.n_nodes, numbers.Integral):
            raise TypeError(f"n_nodes must be an int, got {self.n_nodes!r}")
        if self.n_nodes < 3:
            raise ValueError(f"n_nodes must be >= 3, got {self.n_nodes}")
        if self.geometry_samples is not None:
            if (isinstance(self.geometry_samples, bool)
                    or not isinstance(self.geometry_samples, numbers.Integral)):
                raise TypeError(f"geometry_samples must be an int, got "
                                f"{self.geometry_samples!r}")
            if self.geometry_samples < self.n_nodes:
                raise ValueError(f"geometry_samples must be >= n_nodes = {self.n_nodes}, got "
                                 f"{self.geometry_samples}")
        for name in ("geometry_params", "lateral_params", "pda_params"):
            value = getattr(self, name)
            if value is not None and not isinstance(value, dict):
                raise TypeError(f"{name} must be a dict or None, got {type(value).__name__}")
        if self.random_state is not None and (isinstance(self.random_state, bool) or
                                              not isinstance(self.random_state,
                                                             numbers.Integral)):
            raise TypeError(f"random_state must be an int or None, got {self.random_state!r}")

    @property
    def geometry_samples_(self):
        return 60 * int(self.n_nodes) if self.geometry_samples is None else int(
            self.geometry_samples)

    def _build(self):
        from pda_net._geometry import GeometryLayer
        from pda_net._lateral import LateralConnections

        geometry_params = dict(self.geometry_params or {})
        geometry_params["random_state"] = self.random_state
        self.geometry_ = GeometryLayer(int(self.n_nodes), **geometry_params)
        self.lateral_ = LateralConnections(**(self.lateral_params or {}))
        self.n_samples_seen_ = 0
        self.phase_ = "geometry"

    def _start_pda(self):
        self.pda_ = PDAMap(**(self.pda_params or {}))
        self.pda_.set_geometry(self.geometry_.nodes_, self.lateral_.edges_)
        self.phase_ = "pda"

    # -- learning --------------------------------------------------------------------
    def partial_fit(self, q, qdot, u):
        """Learn from one batch of exploration triples, in order.

        Parameters
        ----------
        q : array_like of shape (N, state_dim)
        qdot : array_like of shape (N, state_dim)
        u : array_like of shape (N, control_dim)

        Returns
        -------
        self
        """
        self._check_hyperparameters()
        q = _as_matrix(q, "q", getattr(self, "state_dim", None))
        qdot = _as_matrix(qdot, "qdot", q.shape[1])
        u = _as_matrix(u, "u", getattr(self, "control_dim", None))
        if not (q.shape[0] == qdot.shape[0] == u.shape[0]):
            raise ValueError(
                f"q, qdot and u must have the same number of rows, got {q.shape[0]}, "
                f"{qdot.shape[0]}, {u.shape[0]}")
        if not hasattr(self, "geometry_"):
            self._build()
            self.state_dim = q.shape[1]
            self.control_dim = u.shape[1]
        start = 0
        if self.phase_ == "geometry":
            n_geometry = min(self.geometry_samples_ - self.n_samples_seen_, q.shape[0])
            if n_geometry > 0:
                self.geometry_.partial_fit(q[:n_geometry], lateral=self.lateral_)
                self.n_samples_seen_ += n_geometry
                start = n_geometry
            if self.n_samples_seen_ >= self.geometry_samples_:
                self._start_pda()
        if self.phase_ == "pda" and start < q.shape[0]:
            self.pda_.partial_fit(q[start:], qdot[start:], u[start:])
            self.n_samples_seen_ += q.shape[0] - start
        return self

    # -- the learned model -----------------------------------------------------------
    @property
    def phi_hat(self):
        """The learned Φ̂ (a :class:`~pda_net.PDAMap`, a ``sim`` PhiHat)."""
        if getattr(self, "phase_", None) != "pda" or not hasattr(self.pda_, "bias_weights_"):
            raise RuntimeError("the PDA map is not trained yet: the network is still in its "
                               "development phase (feed it more exploration samples)")
        return self.pda_

    @property
    def nodes_(self):
        return self.geometry_.nodes_

    @property
    def edges_(self):
        return self.lateral_.edges_

    def drive(self, q, activity, *, speed_gain=1.0):
        """Control straight from an activity map on the nodes (planning → action).

        The interneuron of connection ``i → j`` senses the activity difference along it,
        ``y_ij = κ (a_j − a_i)/‖w_j − w_i‖`` (``κ`` = ``speed_gain``): the component along
        ``d_ij`` of the speed field ``κ ∇a``. The PDA map turns the interneurons of the
        plant's active nodes into the control (:meth:`PDAMap.drive`), so for an activity
        that is linear over the active nodes the result is exactly ``Φ̂(q, κ ∇a)``.

        Parameters
        ----------
        q : array_like of shape (state_dim,)
            Plant position.
        activity : array_like of shape (n_nodes,)
            Activity of the geometry layer's neurons (e.g. an equilibrium activity map).
        speed_gain : float, default 1.0

        Returns
        -------
        ndarray of shape (control_dim,)
        """
        pda = self.phi_hat
        activity = np.asarray(activity, dtype=np.float64)
        if activity.shape != (pda.nodes_.shape[0],):
            raise ValueError(f"activity must have shape ({pda.nodes_.shape[0]},), got "
                             f"{activity.shape}")
        if not np.all(np.isfinite(activity)):
            raise ValueError("activity must be finite")
        length = np.linalg.norm(pda.nodes_[pda.dst_] - pda.nodes_[pda.src_], axis=1)
        difference = activity[pda.dst_] - activity[pda.src_]
        sensed = np.divide(difference, length, out=np.zeros_like(difference),
                           where=length > 0)
        return pda.drive(q, float(speed_gain) * sensed)

    def planner(self, **kwargs):
        """A :class:`~pda_net.NetworkPlanner` on the learned nodes and lateral connections."""
        from pda_net._planning import NetworkPlanner

        return NetworkPlanner(self.geometry_, self.lateral_, **kwargs)
