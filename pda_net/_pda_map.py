"""The Position-and-Direction-to-Action (PDA) map: the control layer of Fig. 9.

The control layer has one *control neuron* per control component. Its inputs come from
*interneurons* that sit on the directed lateral connections ``i → j`` of the geometry layer
(unit direction ``d_ij = (w_j − w_i)/‖w_j − w_i‖``) and from one *bias unit* per node.
At a plant position ``q`` the geometry layer is coarse coded: a few nearby nodes ``i`` are
active with graded weights ``g_i(q)`` (summing to one and continuous in ``q``). The
interneurons of an active node respond linearly to the direction of motion and to the
plant's displacement from the node, both read along the node's connection directions::

    velocity interneuron   y_ij = g_i(q) ⟨d_ij, q̇⟩ / s
    position interneuron   z_ij = g_i(q) ⟨d_ij, q − w_i⟩ / h
    bias unit              g_i(q)

(``s`` is the sensory gain of the velocity channel, ``h`` the typical node spacing; both only
put the inputs on a common scale). A control neuron sums its weighted inputs, so

    Φ̂(q, q̇) = Σ_i g_i(q) [ Â_i q̇ + b_i + P_i (q − w_i) ] = Â(q) q̇ + b̂(q),

which is *linear in the velocity*, as Theorems 2.2-2.4 require, and continuous in ``q``
because the coarse-coding weights are. ``Â_i = Σ_j W_ij d_ijᵀ / s`` and
``P_i = Σ_j V_ij d_ijᵀ / h`` are what the interneuron-to-control connections of node ``i``
add up to.

Learning is a local, Hebbian-type delta rule (Widrow-Hoff). During exploration each control
neuron ``k`` is clamped to the action ``u_k`` that was applied, and a connection from an
interneuron with activity ``y = g_i f`` (``f`` its ungated response) changes by

    ΔW = η · y · (u_k − û_k^(i)) / (ε + ‖f_i‖²),

the product of the presynaptic activity and a postsynaptic error, scaled by the input energy
of the compartment (divisive normalisation, which makes the rule stable for any
``0 < η < 2`` whatever the units of the inputs). Three rules differ only in the error:

* ``rule="local"`` (default): ``û_k^(i)`` is the part of the control neuron's input that
  comes from node ``i``'s own interneurons and bias (a dendritic compartment per node), so
  every node fits a local linear model of the data in its receptive field - locally
  weighted regression. Neighbouring local models then agree where they overlap, and the
  *slope* of the blended b̂(q) is right, not only its value. That slope is what decides
  whether SDS holds the bioreactor at its unstable set point: with the network-error rules
  below the value of Φ̂ was accurate to 0.3 % but ∂b̂/∂c was off by a factor 6-10 and
  the loop settled into a small limit cycle around the second set point.
* ``rule="nlms"``: the error of the whole control neuron, ``û_k = Σ_i g_i û_k^(i)``, and the
  normalisation by the whole input energy;
* ``rule="lms"``: the whole neuron's error, no normalisation (the textbook rule).

Every rule uses only the presynaptic activity and quantities held at the postsynaptic
neuron. An optional per-node annealing (``annealing``) slows a node's synapses down with its
own accumulated activity.
"""

from __future__ import annotations

import numbers

import numpy as np

from sim._jit import njit

__all__ = ["OnlinePDAMap", "PDAMap", "coarse_code", "directed_connections_csr"]

_RULES = {"lms": 0, "nlms": 1, "local": 2}


# ---------------------------------------------------------------------------------------
# geometry helpers (pure functions)


def coarse_code(nodes, q, n_active, width):
    """Graded, continuous occupancy of the nodes by a plant at ``q`` (coarse coding).

    The ``n_active`` nearest nodes are active with weights
    ``g_a ∝ exp(−d_a²/2σ²) − exp(−d_{k+1}²/2σ²)`` (``d_{k+1}`` the distance of the first
    inactive node), normalised to sum to one. Subtracting the first inactive node's kernel
    makes a node's weight reach zero exactly when it leaves the active set, so the weights -
    and Φ̂ - are continuous in ``q``.

    Parameters
    ----------
    nodes : ndarray of shape (n_nodes, dim)
    q : ndarray of shape (N, dim)
    n_active : int
        Number of active nodes ``k`` (clipped to ``n_nodes``).
    width : float
        Kernel width σ (same units as ``q``).

    Returns
    -------
    index : ndarray of shape (N, k), int64
        Active nodes, nearest first.
    weight : ndarray of shape (N, k), float64
        Their weights; each row sums to one.
    """
    n_nodes = nodes.shape[0]
    k = min(int(n_active), n_nodes)
    index = np.empty((q.shape[0], k), dtype=np.int64)
    weight = np.empty((q.shape[0], k), dtype=np.float64)
    # Chunks keep the (N, n_nodes) distance table small.
    chunk = max(1, 2_000_000 // max(n_nodes, 1))
    for start in range(0, q.shape[0], chunk):
        stop = min(start + chunk, q.shape[0])
        d2 = ((q[start:stop, None, :] - nodes[None, :, :]) ** 2).sum(axis=2)
        kk = min(k + 1, n_nodes)
        if kk < n_nodes:
            part = np.argpartition(d2, kk - 1, axis=1)[:, :kk]
        else:
            part = np.broadcast_to(np.arange(n_nodes), (stop - start, n_nodes))
        part_d2 = np.take_along_axis(d2, part, axis=1)
        # Stable sort on (distance, index) makes ties resolve the same way everywhere.
        order = np.lexsort((part, part_d2), axis=1)
        part = np.take_along_axis(part, order, axis=1)
        part_d2 = np.take_along_axis(part_d2, order, axis=1)
        # Kernel values relative to the nearest node's, so far-away q cannot underflow.
        rel = part_d2 - part_d2[:, :1]
        kern = np.exp(-rel / (2.0 * width * width))
        if k < n_nodes:
            raw = kern[:, :k] - kern[:, k : k + 1]
        else:
            raw = kern[:, :k]
        total = raw.sum(axis=1, keepdims=True)
        degenerate = total[:, 0] <= 1e-300
        # Exact ties between the k-th and (k+1)-th node on a whole row (measure zero):
        # fall back to the nearest node alone.
        raw[degenerate] = 0.0
        raw[degenerate, 0] = 1.0
        total[degenerate] = 1.0
        index[start:stop] = part[:, :k]
        weight[start:stop] = raw / total
    return index, weight


def directed_connections_csr(nodes, edges):
    """Both directions of every lateral connection, grouped by source node.

    Parameters
    ----------
    nodes : ndarray of shape (n_nodes, dim)
    edges : ndarray of shape (n_edges, 2), int
        Undirected connections (each pair once, any order).

    Returns
    -------
    indptr : ndarray of shape (n_nodes + 1,), int64
        Connections of source ``i`` are ``indptr[i]:indptr[i + 1]``.
    src, dst : ndarray of shape (n_connections,), int64
        Source and target node of each directed connection, sorted by (src, dst).
    directions : ndarray of shape (n_connections, dim)
        Unit vectors ``d_ij`` from node ``src`` to node ``dst``.
    """
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    keep = edges[:, 0] != edges[:, 1]
    edges = np.unique(np.sort(edges[keep], axis=1), axis=0)
    src = np.concatenate([edges[:, 0], edges[:, 1]])
    dst = np.concatenate([edges[:, 1], edges[:, 0]])
    order = np.lexsort((dst, src))
    src, dst = src[order], dst[order]
    delta = nodes[dst] - nodes[src]
    length = np.linalg.norm(delta, axis=1, keepdims=True)
    # Coincident nodes have no direction; their connection gets a zero vector (inert).
    directions = np.divide(delta, length, out=np.zeros_like(delta), where=length > 0)
    indptr = np.zeros(nodes.shape[0] + 1, dtype=np.int64)
    np.add.at(indptr, src + 1, 1)
    indptr = np.cumsum(indptr)
    return indptr, src, dst, directions


# ---------------------------------------------------------------------------------------
# the learning kernel and its NumPy twin


@njit
def _delta_rule_kernel(gate_index, gate_weight, x, r, u, indptr, directions,
                       connection_weights, bias_weights, node_activity, rates, residual):
    """Sequential delta-rule updates of the PDA map, one sample at a time (in place).

    gate_index, gate_weight : (N, k) active nodes and their coarse-coding weights
    x : (N, dim) scaled velocities q̇/s;  r : (N, k, dim) scaled offsets (q − w_i)/h
    u : (N, m) taught actions;  indptr, directions : the CSR connections of the nodes
    connection_weights : (n_connections, 2, m) [velocity, position] synapses, updated
    bias_weights : (n_nodes, m) bias synapses, updated
    node_activity : (n_nodes,) accumulated coarse-coding weight of each node, updated
    rates : (4,) [η, ε, rule (0 lms, 1 nlms, 2 local), annealing τ (0: none)]
    residual : (N, m) output, u − û (the whole map's error) before each update
    """
    eta = rates[0]
    floor = rates[1]
    rule = int(rates[2])
    annealing = rates[3]
    n_samples, k = gate_index.shape
    dim = x.shape[1]
    m = u.shape[1]
    max_deg = 0
    for i in range(indptr.shape[0] - 1):
        deg = indptr[i + 1] - indptr[i]
        if deg > max_deg:
            max_deg = deg
    # Ungated interneuron responses ⟨d, x⟩ and ⟨d, r⟩ of the active nodes' connections.
    fv = np.empty((k, max_deg))
    fp = np.empty((k, max_deg))
    local_prediction = np.empty((k, m))
    local_energy = np.empty(k)
    prediction = np.empty(m)
    error = np.empty(m)
    for t in range(n_samples):
        for c in range(m):
            prediction[c] = 0.0
        energy = 0.0
        for a in range(k):
            node = gate_index[t, a]
            g = gate_weight[t, a]
            start = indptr[node]
            local_energy[a] = 1.0
            for c in range(m):
                local_prediction[a, c] = bias_weights[node, c]
            for e in range(start, indptr[node + 1]):
                pv = 0.0
                pp = 0.0
                for d in range(dim):
                    pv += directions[e, d] * x[t, d]
                    pp += directions[e, d] * r[t, a, d]
                fv[a, e - start] = pv
                fp[a, e - start] = pp
                local_energy[a] += pv * pv + pp * pp
                for c in range(m):
                    local_prediction[a, c] += (connection_weights[e, 0, c] * pv
                                               + connection_weights[e, 1, c] * pp)
            energy += g * g * local_energy[a]
            for c in range(m):
                prediction[c] += g * local_prediction[a, c]
        for c in range(m):
            residual[t, c] = u[t, c] - prediction[c]
        for a in range(k):
            node = gate_index[t, a]
            g = gate_weight[t, a]
            # Presynaptic activity of node a's interneurons is g·f; the postsynaptic error is
            # the control neuron's (network rules) or that of node a's input compartment.
            if rule == 2:
                step = eta * g / (floor + local_energy[a])
                for c in range(m):
                    error[c] = u[t, c] - local_prediction[a, c]
            else:
                step = eta * g / (floor + energy) if rule == 1 else eta * g
                for c in range(m):
                    error[c] = residual[t, c]
            if annealing > 0.0:
                step = step / (1.0 + node_activity[node] / annealing)
            node_activity[node] += g
            start = indptr[node]
            for e in range(start, indptr[node + 1]):
                for c in range(m):
                    connection_weights[e, 0, c] += step * error[c] * fv[a, e - start]
                    connection_weights[e, 1, c] += step * error[c] * fp[a, e - start]
            for c in range(m):
                bias_weights[node, c] += step * error[c]


def _delta_rule_numpy(gate_index, gate_weight, x, r, u, indptr, directions,
                      connection_weights, bias_weights, node_activity, rates, residual):
    """Slow, obvious NumPy twin of :func:`_delta_rule_kernel` (for the tests)."""
    eta, floor, rule, annealing = rates[0], rates[1], int(rates[2]), rates[3]
    for t in range(gate_index.shape[0]):
        nodes = gate_index[t]
        g = gate_weight[t]
        # Each active node's input vector: ungated [⟨d, x⟩ per connection, ⟨d, r⟩ per
        # connection, 1] and the synapses they meet (views into the weight arrays).
        features, synapses = [], []
        for a, node in enumerate(nodes):
            conns = slice(indptr[node], indptr[node + 1])
            dirs = directions[conns]
            features.append(np.concatenate([dirs @ x[t], dirs @ r[t, a], [1.0]]))
            synapses.append((conns, node))

        def weights_of(a, synapses=synapses):
            conns, node = synapses[a]
            return np.concatenate([connection_weights[conns, 0], connection_weights[conns, 1],
                                   bias_weights[node][None, :]])

        local = [features[a] @ weights_of(a) for a in range(len(nodes))]
        prediction = sum(g[a] * local[a] for a in range(len(nodes)))
        energy = sum(g[a] ** 2 * features[a] @ features[a] for a in range(len(nodes)))
        residual[t] = u[t] - prediction
        for a, node in enumerate(nodes):
            if rule == 2:
                step = eta * g[a] / (floor + features[a] @ features[a])
                error = u[t] - local[a]
            else:
                step = eta * g[a] / (floor + energy) if rule == 1 else eta * g[a]
                error = residual[t]
            if annealing > 0:
                step /= 1.0 + node_activity[node] / annealing
            node_activity[node] += g[a]
            delta = step * np.outer(features[a], error)
            conns, _ = synapses[a]
            deg = conns.stop - conns.start
            connection_weights[conns, 0] += delta[:deg]
            connection_weights[conns, 1] += delta[deg:2 * deg]
            bias_weights[node] += delta[-1]


# ---------------------------------------------------------------------------------------
# validation helpers


def _as_matrix(x, name, ncols=None):
    try:
        arr = np.asarray(x)
    except Exception as exc:  # ragged input
        raise TypeError(f"{name} must be an array of real numbers") from exc
    if arr.dtype == bool or not (np.issubdtype(arr.dtype, np.integer)
                                 or np.issubdtype(arr.dtype, np.floating)):
        raise TypeError(f"{name} must be an array of real numbers, got dtype {arr.dtype}")
    if arr.ndim != 2:
        raise ValueError(f"{name} must be 2-D (n_samples, dim), got shape {arr.shape}")
    if ncols is not None and arr.shape[1] != ncols:
        raise ValueError(f"{name} must have {ncols} columns, got shape {arr.shape}")
    arr = np.ascontiguousarray(arr, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    return arr


def _as_points(x, name, dim):
    """A point (dim,) or points (N, dim) as float64 (N, dim) plus whether it was one point."""
    arr = np.asarray(x, dtype=np.float64) if not isinstance(x, np.ndarray) else x
    if arr.dtype == bool or not (np.issubdtype(arr.dtype, np.integer)
                                 or np.issubdtype(arr.dtype, np.floating)):
        raise TypeError(f"{name} must be an array of real numbers, got dtype {arr.dtype}")
    single = arr.ndim == 1
    arr2 = np.atleast_2d(arr).astype(np.float64, copy=False)
    if arr2.ndim != 2 or arr2.shape[1] != dim:
        raise ValueError(f"{name} must have shape ({dim},) or (N, {dim}), got {arr.shape}")
    if not np.all(np.isfinite(arr2)):
        raise ValueError(f"{name} must be finite")
    return arr2, single


def _positive(value, name, *, integer=False, upper=None):
    kind = numbers.Integral if integer else numbers.Real
    if isinstance(value, bool) or not isinstance(value, kind):
        raise TypeError(f"{name} must be a {'int' if integer else 'real number'}, got {value!r}")
    if not np.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    if upper is not None and value >= upper:
        raise ValueError(f"{name} must be < {upper}, got {value!r}")


# ---------------------------------------------------------------------------------------
# the estimator


class PDAMap:
    """The learned inverse-dynamics estimate Φ̂(q, q̇) = Â(q) q̇ + b̂(q) of the network.

    Satisfies the :class:`sim._protocol.PhiHat` protocol once trained, so every SDS
    controller of :mod:`sim` accepts it. For the arm ``q`` is the configuration θ and the
    "velocity" is the acceleration θ̈ (the simplified inverse dynamics Ψ̂0).

    Parameters
    ----------
    n_active : int, default 5
        Number of coarse-coded active nodes per position.
    width : float, default 1.0
        Coarse-coding kernel width in units of the typical node spacing ``h``.
    learning_rate : float, default 1.0
        η of the delta rule (``0 < η < 2`` for ``rule="nlms"``).
    rule : {"local", "nlms", "lms"}, default "local"
        The error of the delta rule: per node compartment (local, normalised), of the whole
        control neuron (normalised), or plain Widrow-Hoff (see the module docstring).
    normalization_floor : float, default 1e-3
        ε in the normalised rules' ``η/(ε + Σ f²)``.
    velocity_scale : float or None, default None
        Sensory gain ``s`` of the velocity interneurons; ``None`` takes the RMS speed of the
        first training batch.
    position_terms : bool, default True
        Use the position interneurons (a local linear model of b̂ around each node) besides
        the bias units.
    annealing : float or None, default None
        τ of a per-node learning-rate decay: the synapses of node ``i`` learn at
        ``η / (1 + a_i/τ)``, ``a_i`` the node's accumulated coarse-coding activity (a local
        quantity), so late samples average the map instead of overwriting it. ``None``: a
        constant rate (tracks a changing plant).

    Attributes
    ----------
    nodes_ : ndarray of shape (n_nodes, state_dim)
    indptr_, src_, dst_ : ndarray of int64
        The directed connections (CSR by source), see :func:`directed_connections_csr`.
    directions_ : ndarray of shape (n_connections, state_dim)
    spacing_ : float
        ``h``: median distance from a node to its nearest other node.
    velocity_scale_ : float
    connection_weights_ : ndarray of shape (n_connections, 2, control_dim)
        Interneuron → control synapses ([:, 0] velocity, [:, 1] position interneurons).
    bias_weights_ : ndarray of shape (n_nodes, control_dim)
    node_activity_ : ndarray of shape (n_nodes,)
        Accumulated coarse-coding weight of each node over the training samples.
    n_samples_seen_ : int
    state_dim, control_dim : int
    """

    def __init__(self, *, n_active=5, width=1.0, learning_rate=1.0, rule="local",
                 normalization_floor=1e-3, velocity_scale=None, position_terms=True,
                 annealing=None):
        self.n_active = n_active
        self.width = width
        self.learning_rate = learning_rate
        self.rule = rule
        self.normalization_floor = normalization_floor
        self.velocity_scale = velocity_scale
        self.position_terms = position_terms
        self.annealing = annealing

    # -- hyperparameters -------------------------------------------------------------
    def get_params(self):
        """Hyperparameters as a dict (JSON-serialisable)."""
        return {
            "n_active": self.n_active,
            "width": self.width,
            "learning_rate": self.learning_rate,
            "rule": self.rule,
            "normalization_floor": self.normalization_floor,
            "velocity_scale": self.velocity_scale,
            "position_terms": self.position_terms,
            "annealing": self.annealing,
        }

    def _check_hyperparameters(self):
        _positive(self.n_active, "n_active", integer=True)
        _positive(self.width, "width")
        if self.rule not in _RULES:
            raise ValueError(f"rule must be one of {tuple(_RULES)}, got {self.rule!r}")
        _positive(self.learning_rate, "learning_rate",
                  upper=None if self.rule == "lms" else 2.0)
        _positive(self.normalization_floor, "normalization_floor")
        if self.velocity_scale is not None:
            _positive(self.velocity_scale, "velocity_scale")
        if self.annealing is not None:
            _positive(self.annealing, "annealing")
        if not isinstance(self.position_terms, (bool, np.bool_)):
            raise TypeError(f"position_terms must be a bool, got {self.position_terms!r}")

    # -- geometry --------------------------------------------------------------------
    def set_geometry(self, nodes, edges):
        """Attach the map to a learned geometry layer and its lateral connections.

        Resets the learned weights (the interneurons are those of this graph).

        Parameters
        ----------
        nodes : array_like of shape (n_nodes, state_dim)
        edges : array_like of shape (n_edges, 2), int
            Undirected lateral connections between node indices.

        Returns
        -------
        self
        """
        self._check_hyperparameters()
        nodes = _as_matrix(nodes, "nodes")
        if nodes.shape[0] < 2:
            raise ValueError(f"nodes must hold at least 2 nodes, got {nodes.shape[0]}")
        edges_arr = np.asarray(edges)
        if edges_arr.size == 0:
            edges_arr = np.zeros((0, 2), dtype=np.int64)
        if not np.issubdtype(edges_arr.dtype, np.integer):
            raise TypeError(f"edges must be integer node indices, got dtype {edges_arr.dtype}")
        if edges_arr.ndim != 2 or edges_arr.shape[1] != 2:
            raise ValueError(f"edges must have shape (n_edges, 2), got {edges_arr.shape}")
        if edges_arr.size and (edges_arr.min() < 0 or edges_arr.max() >= nodes.shape[0]):
            raise ValueError(f"edges must index nodes 0..{nodes.shape[0] - 1}")
        self.nodes_ = nodes.copy()
        self.state_dim = nodes.shape[1]
        self.indptr_, self.src_, self.dst_, self.directions_ = directed_connections_csr(
            self.nodes_, edges_arr)
        d2 = ((nodes[:, None, :] - nodes[None, :, :]) ** 2).sum(axis=2)
        np.fill_diagonal(d2, np.inf)
        nearest = np.sqrt(d2.min(axis=1))
        positive = nearest[nearest > 0]
        self.spacing_ = float(np.median(positive)) if positive.size else 1.0
        for name in ("connection_weights_", "bias_weights_", "velocity_scale_",
                     "n_samples_seen_", "node_activity_"):
            self.__dict__.pop(name, None)
        self._cache = None
        return self

    @property
    def n_connections(self):
        return int(self.src_.shape[0])

    def _check_bound(self):
        if not hasattr(self, "nodes_"):
            raise RuntimeError("PDAMap has no geometry: call set_geometry(nodes, edges) first")

    def _check_fitted(self):
        self._check_bound()
        if not hasattr(self, "bias_weights_"):
            raise RuntimeError("PDAMap is not trained yet: call partial_fit first")

    # -- learning --------------------------------------------------------------------
    def _init_weights(self, qdot, control_dim):
        self.control_dim = int(control_dim)
        if self.velocity_scale is None:
            rms = float(np.sqrt(np.mean(np.sum(qdot * qdot, axis=1))))
            self.velocity_scale_ = rms if rms > 0 else 1.0
        else:
            self.velocity_scale_ = float(self.velocity_scale)
        self.connection_weights_ = np.zeros((self.n_connections, 2, self.control_dim))
        self.bias_weights_ = np.zeros((self.nodes_.shape[0], self.control_dim))
        self.node_activity_ = np.zeros(self.nodes_.shape[0])
        self.n_samples_seen_ = 0

    def _gate(self, q):
        return coarse_code(self.nodes_, q, self.n_active, self.width * self.spacing_)

    def _inputs(self, q, qdot):
        index, weight = self._gate(q)
        x = qdot / self.velocity_scale_
        if self.position_terms:
            r = (q[:, None, :] - self.nodes_[index]) / self.spacing_
        else:
            r = np.zeros((q.shape[0], index.shape[1], q.shape[1]))
        return index, weight, np.ascontiguousarray(x), np.ascontiguousarray(r)

    def partial_fit(self, q, qdot, u, *, kernel="numba"):
        """One pass of the delta rule over exploration triples, in order.

        Parameters
        ----------
        q : array_like of shape (N, state_dim)
            Positions (states; for the arm, configurations θ).
        qdot : array_like of shape (N, state_dim)
            Directions of motion (velocities ċ; for the arm, accelerations θ̈).
        u : array_like of shape (N, control_dim)
            The actions that produced them.
        kernel : {"numba", "numpy"}
            The compiled kernel or its slow NumPy twin (same arithmetic).

        Returns
        -------
        self
        """
        self._check_bound()
        q = _as_matrix(q, "q", self.state_dim)
        qdot = _as_matrix(qdot, "qdot", self.state_dim)
        u = _as_matrix(u, "u")
        if not (q.shape[0] == qdot.shape[0] == u.shape[0]):
            raise ValueError(
                f"q, qdot and u must have the same number of rows, got {q.shape[0]}, "
                f"{qdot.shape[0]}, {u.shape[0]}")
        if not hasattr(self, "bias_weights_"):
            self._init_weights(qdot, u.shape[1])
        elif u.shape[1] != self.control_dim:
            raise ValueError(f"u must have {self.control_dim} columns, got {u.shape[1]}")
        if kernel not in ("numba", "numpy"):
            raise ValueError(f"kernel must be 'numba' or 'numpy', got {kernel!r}")
        self._learn(q, qdot, u, kernel)
        return self

    def _learn(self, q, qdot, u, kernel="numba"):
        """Trusting core of :meth:`partial_fit`; returns the pre-update residuals (N, m)."""
        residual = np.empty_like(u)
        if q.shape[0] == 0:
            return residual
        index, weight, x, r = self._inputs(q, qdot)
        core = _delta_rule_kernel if kernel == "numba" else _delta_rule_numpy
        rates = np.array([float(self.learning_rate), float(self.normalization_floor),
                          float(_RULES[self.rule]),
                          0.0 if self.annealing is None else float(self.annealing)])
        core(index, weight, x, r, u, self.indptr_, self.directions_,
             self.connection_weights_, self.bias_weights_, self.node_activity_, rates,
             residual)
        self.n_samples_seen_ += q.shape[0]
        self._cache = None
        self.last_residual_ = residual
        return residual

    # -- the learned model -----------------------------------------------------------
    def node_models(self):
        """The per-node local models the connections add up to.

        Returns
        -------
        A_nodes : ndarray of shape (n_nodes, control_dim, state_dim)
            ``Â_i = Σ_j W_ij d_ijᵀ / s``.
        b_nodes : ndarray of shape (n_nodes, control_dim)
            Bias synapses ``b_i``.
        P_nodes : ndarray of shape (n_nodes, control_dim, state_dim)
            ``P_i = Σ_j V_ij d_ijᵀ / h`` (zero without position terms).
        """
        self._check_fitted()
        if getattr(self, "_cache", None) is None:
            n_nodes = self.nodes_.shape[0]
            A = np.zeros((n_nodes, self.control_dim, self.state_dim))
            P = np.zeros_like(A)
            np.add.at(A, self.src_,
                      self.connection_weights_[:, 0, :, None] * self.directions_[:, None, :])
            np.add.at(P, self.src_,
                      self.connection_weights_[:, 1, :, None] * self.directions_[:, None, :])
            self._cache = (A / self.velocity_scale_, self.bias_weights_.copy(),
                           P / self.spacing_)
        return self._cache

    def _local(self, q):
        A_nodes, b_nodes, P_nodes = self.node_models()
        index, weight = self._gate(q)
        A = np.einsum("na,namd->nmd", weight, A_nodes[index])
        offset = q[:, None, :] - self.nodes_[index]
        b = np.einsum("na,nam->nm", weight,
                      b_nodes[index] + np.einsum("namd,nad->nam", P_nodes[index], offset))
        return A, b

    def A_hat(self, q):
        """Â(q): ndarray of shape (control_dim, state_dim), or (N, control_dim, state_dim)."""
        self._check_fitted()
        q2, single = _as_points(q, "q", self.state_dim)
        A, _ = self._local(q2)
        return A[0] if single else A

    def b_hat(self, q):
        """b̂(q): ndarray of shape (control_dim,), or (N, control_dim)."""
        self._check_fitted()
        q2, single = _as_points(q, "q", self.state_dim)
        _, b = self._local(q2)
        return b[0] if single else b

    def __call__(self, q, qdot):
        """Φ̂(q, q̇) = Â(q) q̇ + b̂(q): shape (control_dim,) or (N, control_dim)."""
        self._check_fitted()
        q2, single = _as_points(q, "q", self.state_dim)
        qdot2, single_v = _as_points(qdot, "qdot", self.state_dim)
        if qdot2.shape[0] != q2.shape[0]:
            raise ValueError(f"q and qdot must hold as many points, got {q2.shape[0]} and "
                             f"{qdot2.shape[0]}")
        A, b = self._local(q2)
        out = np.einsum("nmd,nd->nm", A, qdot2) + b
        return out[0] if single and single_v else out

    predict = __call__

    def drive(self, q, interneuron_activity):
        """Control straight from interneuron activities (speed-field → action).

        When the interneurons of the active nodes carry a speed field's components along
        their connections, ``y_ij = ⟨d_ij, v(q)⟩``, the control neurons output
        ``Σ_i g_i(q) [Σ_j W_ij y_ij / s + b_i + P_i (q − w_i)]``, which equals Φ̂(q, v(q)).

        Parameters
        ----------
        q : array_like of shape (state_dim,)
        interneuron_activity : array_like of shape (n_connections,)
            Activity of each directed connection's interneuron, in velocity units, in the
            order of ``src_``/``dst_``.

        Returns
        -------
        ndarray of shape (control_dim,)
        """
        self._check_fitted()
        q2, _ = _as_points(q, "q", self.state_dim)
        y = np.asarray(interneuron_activity, dtype=np.float64)
        if y.shape != (self.n_connections,):
            raise ValueError(f"interneuron_activity must have shape ({self.n_connections},),"
                             f" got {y.shape}")
        if not np.all(np.isfinite(y)):
            raise ValueError("interneuron_activity must be finite")
        _, b_nodes, P_nodes = self.node_models()
        index, weight = self._gate(q2)
        out = np.zeros(self.control_dim)
        for a in range(index.shape[1]):
            i = index[0, a]
            conns = slice(self.indptr_[i], self.indptr_[i + 1])
            from_speed = self.connection_weights_[conns, 0, :].T @ y[conns]
            out += weight[0, a] * (from_speed / self.velocity_scale_ + b_nodes[i]
                                   + P_nodes[i] @ (q2[0] - self.nodes_[i]))
        return out

    def rank_deficient_nodes(self):
        """Indices of nodes whose connection directions do not span the state space."""
        self._check_bound()
        bad = []
        for i in range(self.nodes_.shape[0]):
            dirs = self.directions_[self.indptr_[i]:self.indptr_[i + 1]]
            if dirs.shape[0] < self.state_dim or np.linalg.matrix_rank(dirs) < self.state_dim:
                bad.append(i)
        return np.array(bad, dtype=np.int64)


class OnlinePDAMap:
    """A PDA map that keeps learning inside the closed loop (Corollary 2.5).

    The Python loop of :func:`sim.simulate` calls :meth:`observe` at every control tick with
    the state, the measured velocity and the control held during the last period; the map
    takes one delta-rule step on that triple. Corollary 2.5: the any-order SDS loop stays
    stable while Φ̂ changes, by any rule, as long as ``AᵀÂ(t)`` and ``Â(t)ᵀÂ(t)`` stay
    uniformly positive definite; :attr:`history_` records both margins (at the current state
    and, with ``domain_states``, the worst over a sample of the domain) so a run can show it.

    Parameters
    ----------
    pda : PDAMap
        A trained map; it is copied unless ``copy=False``.
    learning_rate : float, optional
        η of the on-line steps (default: the map's own).
    true_A : callable q -> ndarray of shape (control_dim, state_dim), optional
        The plant's true A(q), only to record the ``AᵀÂ`` margin (a simulation knows it).
    phi_true : callable (q, qdot) -> ndarray of shape (control_dim,), optional
        The plant's true inverse dynamics, only to record the error of Φ̂ on
        ``domain_states`` × ``domain_velocities``.
    domain_states, domain_velocities : ndarray of shape (n, state_dim), optional
    record_every : int, default 10
        Record the domain-wide numbers every this many ticks.
    midpoint : bool, default True
        Associate the triple with the midpoint of the last two observed states rather than
        the current one: a finite-difference velocity is the average over the last control
        period, which belongs to the middle of that period (an O(T²) instead of an O(T)
        mismatch; it matters for the bioreactor's 0.5 s hold). The first tick, which has no
        previous state, is not learned from.
    copy : bool, default True

    Attributes
    ----------
    pda : PDAMap
        The learning map.
    history_ : dict of lists
        ``tick``, ``residual`` (‖u − Φ̂‖ of each observed triple before the step),
        ``cross``/``gram`` (margins at the current state), and every ``record_every`` ticks
        ``domain_tick``, ``domain_cross_min``, ``domain_gram_min``, ``domain_error_median``.
    """

    def __init__(self, pda, *, learning_rate=None, true_A=None, phi_true=None,
                 domain_states=None, domain_velocities=None, record_every=10,
                 midpoint=True, copy=True):
        import copy as copy_module

        if not isinstance(pda, PDAMap):
            raise TypeError(f"pda must be a PDAMap, got {type(pda).__name__}")
        pda._check_fitted()
        self.pda = copy_module.deepcopy(pda) if copy else pda
        if learning_rate is not None:
            self.pda.learning_rate = learning_rate
            self.pda._check_hyperparameters()
        self.true_A = true_A
        self.phi_true = phi_true
        self.domain_states = (None if domain_states is None
                              else _as_matrix(domain_states, "domain_states", pda.state_dim))
        self.domain_velocities = (None if domain_velocities is None else _as_matrix(
            domain_velocities, "domain_velocities", pda.state_dim))
        _positive(record_every, "record_every", integer=True)
        self.record_every = int(record_every)
        self.midpoint = bool(midpoint)
        self._previous_q = None
        if self.domain_states is not None and true_A is not None:
            self._domain_A = np.array([true_A(q) for q in self.domain_states])
        if phi_true is not None and self.domain_states is not None:
            if self.domain_velocities is None:
                raise ValueError("phi_true needs domain_velocities")
            self._domain_phi = np.array([phi_true(q, v) for q, v in zip(
                self.domain_states, self.domain_velocities, strict=True)])
        self.history_ = {key: [] for key in (
            "tick", "residual", "cross", "gram", "domain_tick", "domain_cross_min",
            "domain_gram_min", "domain_error_median")}
        self._record_domain(0)

    @property
    def state_dim(self):
        return self.pda.state_dim

    @property
    def control_dim(self):
        return self.pda.control_dim

    def A_hat(self, q):
        return self.pda.A_hat(q)

    def b_hat(self, q):
        return self.pda.b_hat(q)

    def __call__(self, q, qdot):
        return self.pda(q, qdot)

    @staticmethod
    def _margins(A_hat, A_true):
        cross = A_true.T @ A_hat
        gram = A_hat.T @ A_hat
        return (float(np.linalg.eigvalsh(0.5 * (cross + cross.T))[0]),
                float(np.linalg.eigvalsh(0.5 * (gram + gram.T))[0]))

    def _record_domain(self, tick):
        h = self.history_
        if self.domain_states is None:
            return
        A_hat = self.pda.A_hat(self.domain_states)
        h["domain_tick"].append(tick)
        if self.true_A is not None:
            cross = np.einsum("nki,nkj->nij", self._domain_A, A_hat)
            gram = np.einsum("nki,nkj->nij", A_hat, A_hat)
            h["domain_cross_min"].append(float(np.linalg.eigvalsh(
                0.5 * (cross + cross.transpose(0, 2, 1)))[:, 0].min()))
            h["domain_gram_min"].append(float(np.linalg.eigvalsh(
                0.5 * (gram + gram.transpose(0, 2, 1)))[:, 0].min()))
        if self.phi_true is not None:
            estimate = self.pda(self.domain_states, self.domain_velocities)
            rel = (np.linalg.norm(estimate - self._domain_phi, axis=1)
                   / np.linalg.norm(self._domain_phi, axis=1))
            h["domain_error_median"].append(float(np.median(rel)))

    def observe(self, q, qdot_measured, control_held):
        """One on-line step on ``(q, q̇_meas, u_held)`` (called by the sim loop)."""
        q = np.asarray(q, dtype=np.float64).reshape(1, -1)
        qdot = np.asarray(qdot_measured, dtype=np.float64).reshape(1, -1)
        u = np.asarray(control_held, dtype=np.float64).reshape(1, -1)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qdot))
                and np.all(np.isfinite(u))):
            return
        previous, self._previous_q = self._previous_q, q
        if self.midpoint:
            if previous is None:
                return
            q = 0.5 * (q + previous)
        self.pda._learn(q, qdot, u)
        h = self.history_
        tick = len(h["tick"]) + 1
        h["tick"].append(tick)
        h["residual"].append(float(np.linalg.norm(self.pda.last_residual_[0])
                                   if hasattr(self.pda, "last_residual_") else np.nan))
        if self.true_A is not None:
            cross, gram = self._margins(self.pda.A_hat(q[0]), self.true_A(q[0]))
            h["cross"].append(cross)
            h["gram"].append(gram)
        if tick % self.record_every == 0:
            self._record_domain(tick)
