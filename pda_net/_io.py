"""Saving and loading a :class:`~pda_net.PDANetwork` as a validated ``.npz`` file.

The file holds plain arrays only (loaded with ``allow_pickle=False``): a schema version, the
hyperparameters and the bookkeeping as JSON strings, and the learned arrays of each layer
under ``geometry.*``, ``lateral.*`` and ``pda.*``. On load every array is checked against
:data:`_SPEC` - present, exactly the dtype written (float64 or int64), the right shape (sizes
tied together: the number of nodes, the dimension, the number of connections ...), finite,
indices in range, the lateral adjacency symmetric with equal ages in both directions - and
any failure raises :class:`ModelFileError` naming the array. Files are written to a
temporary file in the target directory (created with the permissions of any new file, i.e.
``0o666`` less the umask) and moved into place with :func:`os.replace`, so an interrupted
save never leaves a truncated model behind.

A saved network resumes learning exactly where it stopped: the geometry layer's generator is
seeded by (seed, samples seen), and every other learned quantity is in the file, so
``load_network(save_network(net))`` continues bit for bit like ``net`` would.
"""

from __future__ import annotations

import json
import os
import secrets
import zipfile

import numpy as np

__all__ = ["SCHEMA_VERSION", "ModelFileError", "load_network", "save_network"]

SCHEMA_VERSION = 1
_FORMAT = "pda_net.PDANetwork"


class ModelFileError(ValueError):
    """A model file that cannot be loaded: unreadable, wrong version, or a bad array."""


# name -> (dtype kind, shape, phase). The kind is "f" (exactly float64) or "i" (exactly
# int64): save_network writes those dtypes, and anything else in a file was not written by
# it (a float32 copy of the nodes would otherwise be cast silently). Shape entries are ints
# or size symbols bound while checking: N nodes, P = N + 1, D state dimension, M control
# dimension, E directed connections, C adjacency capacity. The phase says when the array
# must be present.
_SPEC = {
    "geometry.nodes_": ("f", ("N", "D"), "always"),
    "geometry.win_counts_": ("i", ("N",), "always"),
    "geometry.last_win_": ("i", ("N",), "always"),
    "geometry.state_": ("f", (4,), "always"),
    "geometry.dead_queue_": ("i", ("N",), "always"),
    "lateral.adjacency_": ("i", ("N", "C"), "always"),
    "lateral.adjacency_ages_": ("i", ("N", "C"), "always"),
    "pda.nodes_": ("f", ("N", "D"), "pda"),
    "pda.indptr_": ("i", ("P",), "pda"),
    "pda.src_": ("i", ("E",), "pda"),
    "pda.dst_": ("i", ("E",), "pda"),
    "pda.directions_": ("f", ("E", "D"), "pda"),
    "pda.spacing_": ("f", (), "pda"),
    "pda.connection_weights_": ("f", ("E", 2, "M"), "trained"),
    "pda.bias_weights_": ("f", ("N", "M"), "trained"),
    "pda.node_activity_": ("f", ("N",), "trained"),
    "pda.velocity_scale_": ("f", (), "trained"),
    "pda.n_samples_seen_": ("i", (), "trained"),
}
_GEOMETRY_ATTRS = ("nodes_", "win_counts_", "last_win_", "state_", "dead_queue_")
_LATERAL_ATTRS = ("adjacency_", "adjacency_ages_")
_PDA_GEOMETRY_ATTRS = ("nodes_", "indptr_", "src_", "dst_", "directions_", "spacing_")
_PDA_TRAINED_ATTRS = ("connection_weights_", "bias_weights_", "node_activity_",
                      "velocity_scale_", "n_samples_seen_")


_DTYPES = {"f": np.dtype(np.float64), "i": np.dtype(np.int64)}


def _json_array(value):
    return np.array(json.dumps(value))


def _open_new_file(directory):
    """Create a fresh temporary ``.npz`` in ``directory``; return (file descriptor, path).

    Unlike :func:`tempfile.mkstemp` (mode 0600), the file is created with mode 0o666, so the
    kernel applies the umask (and any default ACL of the directory) exactly as it does for a
    file created with ``open(path, "w")``: the saved model gets the usual permissions.
    """
    flags = (os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0)
             | getattr(os, "O_CLOEXEC", 0))
    while True:
        tmp = os.path.join(directory, f".tmp-{secrets.token_hex(8)}.npz")
        try:
            return os.open(tmp, flags, 0o666), tmp
        except FileExistsError:  # a name collision (2^-64): draw another name
            continue


def save_network(network, path, *, training=None):
    """Write ``network`` to ``path`` (``.npz``), atomically.

    Parameters
    ----------
    network : PDANetwork
        A network that has seen at least one batch.
    path : str or os.PathLike
    training : dict, optional
        JSON-serialisable bookkeeping of a training run (exploration state, counters), read
        back as ``training_state_`` by :func:`load_network`.

    Returns
    -------
    str
        The path written.
    """
    from pda_net._network import PDANetwork

    if not isinstance(network, PDANetwork):
        raise TypeError(f"network must be a PDANetwork, got {type(network).__name__}")
    if not hasattr(network, "geometry_"):
        raise ValueError("network is not fitted: nothing to save")
    pda = getattr(network, "pda_", None) if network.phase_ == "pda" else None
    trained = pda is not None and hasattr(pda, "bias_weights_")
    arrays = {
        "schema_version": np.array(SCHEMA_VERSION, dtype=np.int64),
        "format": np.array(_FORMAT),
        "hyperparameters": _json_array(network.get_params()),
        "state": _json_array({
            "n_samples_seen": int(network.n_samples_seen_),
            "phase": network.phase_,
            "pda_trained": bool(trained),
            "state_dim": int(network.state_dim),
            "control_dim": int(network.control_dim),
        }),
        "training": _json_array(training),
    }
    sources = [(f"geometry.{name}", network.geometry_, name) for name in _GEOMETRY_ATTRS]
    sources += [(f"lateral.{name}", network.lateral_, name) for name in _LATERAL_ATTRS]
    if pda is not None:
        sources += [(f"pda.{name}", pda, name)
                    for name in _PDA_GEOMETRY_ATTRS + (_PDA_TRAINED_ATTRS if trained else ())]
    for key, owner, name in sources:
        # The exact dtypes load_network demands (a no-op here; int32 on other platforms
        # is widened safely).
        arrays[key] = np.asarray(getattr(owner, name)).astype(_DTYPES[_SPEC[key][0]],
                                                              casting="safe", copy=False)
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    fd, tmp = _open_new_file(directory)
    try:
        with os.fdopen(fd, "wb") as handle:
            np.savez_compressed(handle, **arrays)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def _read_json(data, key, path):
    if key not in data:
        raise ModelFileError(f"{path}: missing array {key!r}")
    arr = data[key]
    if arr.shape != () or arr.dtype.kind != "U":
        raise ModelFileError(f"{path}: array {key!r} must be a JSON string")
    try:
        return json.loads(str(arr))
    except json.JSONDecodeError as exc:
        raise ModelFileError(f"{path}: array {key!r} is not valid JSON: {exc}") from exc


def _check_dtype(name, arr, kind, path):
    if arr.dtype != _DTYPES[kind]:
        raise ModelFileError(f"{path}: array {name!r} must have dtype {_DTYPES[kind]}, "
                             f"found {arr.dtype}")


def _check_array(name, arr, kind, shape, sizes, path):
    if arr.ndim != len(shape):
        raise ModelFileError(f"{path}: array {name!r} must have {len(shape)} dimensions, got "
                             f"shape {arr.shape}")
    for axis, (want, got) in enumerate(zip(shape, arr.shape, strict=True)):
        if isinstance(want, str):
            bound = sizes.setdefault(want, got)
            if bound != got:
                raise ModelFileError(f"{path}: array {name!r} has size {got} on axis {axis}, "
                                     f"expected {want} = {bound}")
        elif want != got:
            raise ModelFileError(f"{path}: array {name!r} has size {got} on axis {axis}, "
                                 f"expected {want}")
    if kind == "f" and not np.all(np.isfinite(arr)):
        raise ModelFileError(f"{path}: array {name!r} contains non-finite values")


def _check_index(name, arr, low, high, path):
    if arr.size and (arr.min() < low or arr.max() >= high):
        raise ModelFileError(f"{path}: array {name!r} holds indices outside [{low}, {high})")


def _check_adjacency(adjacency, ages, path):
    """The lateral rows must describe an undirected graph: no self-loops, no repeated
    neighbour in a row, j in row i exactly when i is in row j, with the same non-negative age
    in both slots. The learning kernel relies on this (it looks up the reverse slot of every
    connection), and an entry overwritten by -1 would otherwise silently drop a connection.
    """
    n = adjacency.shape[0]
    i, p = np.nonzero(adjacency >= 0)
    j = adjacency[i, p]
    if np.any(i == j):
        raise ModelFileError(f"{path}: array 'lateral.adjacency_' connects node "
                             f"{int(i[i == j][0])} to itself")
    forward = i * n + j
    order = np.argsort(forward, kind="stable")
    forward, slot_age = forward[order], ages[i, p][order]
    repeated = np.flatnonzero(np.diff(forward) == 0)
    if repeated.size:
        k = forward[repeated[0]]
        raise ModelFileError(f"{path}: array 'lateral.adjacency_' lists node {int(k % n)} "
                             f"twice in row {int(k // n)}")
    backward = j[order] * n + i[order]  # key of the reverse slot of each sorted slot
    at = np.minimum(np.searchsorted(forward, backward), max(forward.size - 1, 0))
    missing = np.flatnonzero(forward[at] != backward)
    if missing.size:
        k = backward[missing[0]]
        raise ModelFileError(f"{path}: array 'lateral.adjacency_' is not symmetric: node "
                             f"{int(k % n)} lists {int(k // n)} but not the reverse")
    if np.any(slot_age < 0) or np.any(slot_age[at] != slot_age):
        raise ModelFileError(f"{path}: array 'lateral.adjacency_ages_' must hold the same "
                             f"non-negative age in both directions of every connection")


def load_network(path):
    """Read a network written by :func:`save_network`, checking every array.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    PDANetwork
        With ``training_state_`` (the ``training`` dict given to :func:`save_network`, or
        None).

    Raises
    ------
    FileNotFoundError
        No such file.
    ModelFileError
        Not a readable model file, a different schema version, or an array that is missing,
        of the wrong dtype or shape, non-finite, or with indices out of range.
    """
    from pda_net._network import PDANetwork
    from pda_net._pda_map import PDAMap

    path = os.fspath(path)
    if not os.path.exists(path):
        raise FileNotFoundError(f"no such model file: {path}")
    if not zipfile.is_zipfile(path):
        # Checked first: np.load would try other formats and, with allow_pickle=False,
        # complain about "pickled data" for any file that is not .npy or .npz.
        raise ModelFileError(f"{path}: not an .npz archive (the file is not a zip file; "
                             f"model files are written by pda_net.save_network)")
    try:
        with np.load(path, allow_pickle=False) as npz:
            data = {key: npz[key] for key in npz.files}
    except (zipfile.BadZipFile, OSError, EOFError, ValueError, KeyError) as exc:
        raise ModelFileError(f"{path}: not a readable .npz model file ({exc})") from exc
    if "schema_version" not in data:
        raise ModelFileError(f"{path}: missing array 'schema_version' (not a pda_net model)")
    version = data["schema_version"]
    if version.shape != () or version.dtype.kind not in "iu":
        raise ModelFileError(f"{path}: array 'schema_version' must be an integer scalar")
    if int(version) != SCHEMA_VERSION:
        raise ModelFileError(f"{path}: schema version {int(version)} is not supported "
                             f"(this version of pda_net reads version {SCHEMA_VERSION})")
    if "format" not in data or str(data["format"]) != _FORMAT:
        raise ModelFileError(f"{path}: array 'format' must be {_FORMAT!r}")
    hyper = _read_json(data, "hyperparameters", path)
    state = _read_json(data, "state", path)
    training = _read_json(data, "training", path)
    try:
        network = PDANetwork(**hyper)
        network._check_hyperparameters()
        phase = state["phase"]
        n_seen = int(state["n_samples_seen"])
        trained = bool(state["pda_trained"])
        sizes = {"N": int(hyper["n_nodes"]), "D": int(state["state_dim"]),
                 "M": int(state["control_dim"])}
    except (TypeError, KeyError, ValueError) as exc:
        raise ModelFileError(f"{path}: bad hyperparameters or state: {exc}") from exc
    if phase not in ("geometry", "pda"):
        raise ModelFileError(f"{path}: unknown phase {phase!r}")
    sizes["P"] = sizes["N"] + 1
    needed = {name: (kind, shape) for name, (kind, shape, when) in _SPEC.items()
              if when == "always" or (when == "pda" and phase == "pda")
              or (when == "trained" and trained)}
    # Presence and exact dtype of every array first, so a wrong dtype is reported as such
    # (not as, e.g., a float32 copy "differing" from the float64 one).
    for name, (kind, _) in needed.items():
        if name not in data:
            raise ModelFileError(f"{path}: missing array {name!r}")
        _check_dtype(name, data[name], kind, path)
    for name, (kind, shape) in needed.items():
        _check_array(name, data[name], kind, shape, sizes, path)
    n = sizes["N"]
    _check_index("lateral.adjacency_", data["lateral.adjacency_"], -1, n, path)
    _check_adjacency(data["lateral.adjacency_"], data["lateral.adjacency_ages_"], path)
    if phase == "pda":
        for name in ("pda.src_", "pda.dst_"):
            _check_index(name, data[name], 0, n, path)
        indptr = data["pda.indptr_"]
        if indptr[0] != 0 or indptr[-1] != sizes["E"] or np.any(np.diff(indptr) < 0):
            raise ModelFileError(f"{path}: array 'pda.indptr_' is not a valid CSR pointer")
        if not np.array_equal(data["pda.nodes_"], data["geometry.nodes_"]):
            raise ModelFileError(f"{path}: array 'pda.nodes_' differs from 'geometry.nodes_'")

    network._build()
    geometry = network.geometry_
    for name in _GEOMETRY_ATTRS:
        value = data[f"geometry.{name}"]
        setattr(geometry, name, np.ascontiguousarray(
            value, dtype=np.float64 if value.dtype.kind == "f" else np.int64))
    geometry.n_features_in_ = sizes["D"]
    lateral = network.lateral_
    for name in _LATERAL_ATTRS:
        setattr(lateral, name, np.ascontiguousarray(data[f"lateral.{name}"], dtype=np.int64))
    lateral.n_nodes_ = n
    network.n_samples_seen_ = n_seen
    network.phase_ = phase
    network.state_dim = sizes["D"]
    network.control_dim = sizes["M"]
    if phase == "pda":
        pda = PDAMap(**(network.pda_params or {}))
        pda._check_hyperparameters()
        pda.nodes_ = np.ascontiguousarray(data["pda.nodes_"], dtype=np.float64)
        for name in ("indptr_", "src_", "dst_"):
            setattr(pda, name, np.ascontiguousarray(data[f"pda.{name}"], dtype=np.int64))
        pda.directions_ = np.ascontiguousarray(data["pda.directions_"], dtype=np.float64)
        pda.spacing_ = float(data["pda.spacing_"])
        pda.state_dim = sizes["D"]
        pda._cache = None
        if trained:
            pda.control_dim = sizes["M"]
            pda.connection_weights_ = np.ascontiguousarray(data["pda.connection_weights_"],
                                                           dtype=np.float64)
            pda.bias_weights_ = np.ascontiguousarray(data["pda.bias_weights_"],
                                                     dtype=np.float64)
            pda.node_activity_ = np.ascontiguousarray(data["pda.node_activity_"],
                                                      dtype=np.float64)
            pda.velocity_scale_ = float(data["pda.velocity_scale_"])
            if pda.velocity_scale_ <= 0:
                raise ModelFileError(f"{path}: array 'pda.velocity_scale_' must be > 0")
            pda.n_samples_seen_ = int(data["pda.n_samples_seen_"])
        network.pda_ = pda
    network.training_state_ = training
    return network
