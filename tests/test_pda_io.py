"""Saved networks: exact round trip, resumable learning, and clear errors on bad files."""

import json
import os
import stat
import zipfile

import numpy as np
import pytest

from pda_net import Exploration, ModelFileError, PDANetwork, load_network, save_network
from pda_net._io import SCHEMA_VERSION


def _train(n_samples, seed=0, n_nodes=30):
    exploration = Exploration("bioreactor", random_state=seed)
    network = PDANetwork(n_nodes, random_state=seed)
    done = 0
    while done < n_samples:
        network.partial_fit(*exploration.sample(500))
        done += 500
    return network, exploration


@pytest.fixture(scope="module")
def trained():
    return _train(4000)


@pytest.fixture()
def saved(trained, tmp_path):
    path = tmp_path / "model.npz"
    save_network(trained[0], path, training={"note": "fixture"})
    return path


def _arrays(path):
    with np.load(path, allow_pickle=False) as data:
        return {key: data[key] for key in data.files}


def _rewrite(path, arrays):
    with open(path, "wb") as handle:
        np.savez(handle, **arrays)


def test_round_trip_gives_bit_identical_phi_hat(trained, saved):
    network, _ = trained
    loaded = load_network(saved)
    q, qdot, _ = Exploration("bioreactor", random_state=123).sample(200)
    np.testing.assert_array_equal(loaded.phi_hat(q, qdot), network.phi_hat(q, qdot))
    np.testing.assert_array_equal(loaded.phi_hat.A_hat(q), network.phi_hat.A_hat(q))
    np.testing.assert_array_equal(loaded.nodes_, network.nodes_)
    np.testing.assert_array_equal(loaded.edges_, network.edges_)
    assert loaded.training_state_ == {"note": "fixture"}
    assert loaded.get_params() == network.get_params()


def test_loaded_network_keeps_learning_exactly_like_the_original(tmp_path):
    # Saved mid-development: the geometry layer, its generator (seeded by seed and samples
    # seen) and the lateral ages must all be in the file for the continuation to match.
    network, exploration = _train(1000, seed=5)
    path = tmp_path / "mid.npz"
    save_network(network, path)
    loaded = load_network(path)
    stream_state = exploration.get_state()
    other = Exploration("bioreactor", random_state=5).set_state(stream_state)
    for _ in range(8):
        network.partial_fit(*exploration.sample(500))
        loaded.partial_fit(*other.sample(500))
    np.testing.assert_array_equal(loaded.nodes_, network.nodes_)
    np.testing.assert_array_equal(loaded.edges_, network.edges_)
    np.testing.assert_array_equal(loaded.pda_.connection_weights_,
                                  network.pda_.connection_weights_)


def test_write_is_atomic_and_leaves_no_temporary_files(trained, tmp_path):
    path = tmp_path / "m.npz"
    save_network(trained[0], path)
    save_network(trained[0], path)  # overwrite in place
    assert sorted(os.listdir(tmp_path)) == ["m.npz"]
    with pytest.raises(FileNotFoundError):
        save_network(trained[0], tmp_path / "missing-dir" / "m.npz")
    assert sorted(os.listdir(tmp_path)) == ["m.npz"]


@pytest.mark.parametrize("umask", [0o022, 0o002, 0o077], ids=["022", "002", "077"])
def test_saved_file_has_the_permissions_of_a_normally_created_file(trained, tmp_path, umask):
    # tempfile.mkstemp would give 0600 whatever the umask; a model file should be as
    # readable as any other file its user creates (0666 less the umask).
    old = os.umask(umask)
    try:
        reference = tmp_path / "reference.txt"
        with open(reference, "w"):
            pass
        path = save_network(trained[0], tmp_path / "model.npz")
    finally:
        os.umask(old)
    mode = stat.S_IMODE(os.stat(path).st_mode)
    assert mode == stat.S_IMODE(os.stat(reference).st_mode) == 0o666 & ~umask


def test_unfitted_network_is_not_saved(tmp_path):
    with pytest.raises(ValueError, match="not fitted"):
        save_network(PDANetwork(10), tmp_path / "x.npz")
    with pytest.raises(TypeError, match="PDANetwork"):
        save_network(object(), tmp_path / "x.npz")


def _drop(name):
    def edit(arrays):
        del arrays[name]
    return edit


def _set(name, value):
    def edit(arrays):
        arrays[name] = value(arrays[name]) if callable(value) else value
    return edit


def _with_nan(name):
    def edit(arrays):
        bad = arrays[name].astype(float).copy()
        bad.flat[0] = np.nan
        arrays[name] = bad
    return edit


def _first_connection(adjacency):
    """(row, slot) of the first stored connection, and (row, slot) of a free slot of row."""
    i, p = np.argwhere(adjacency >= 0)[0]
    free = np.flatnonzero(adjacency[i] < 0)[0]
    return i, p, free


def _adjacency_edit(change):
    def edit(arrays):
        adjacency = arrays["lateral.adjacency_"].copy()
        ages = arrays["lateral.adjacency_ages_"].copy()
        change(adjacency, ages, *_first_connection(adjacency))
        arrays["lateral.adjacency_"], arrays["lateral.adjacency_ages_"] = adjacency, ages
    return edit


def _drop_one_direction(adjacency, ages, i, p, free):
    adjacency[i, p] = -1  # the empty-slot marker: j no longer in row i, i still in row j


def _age_one_direction(adjacency, ages, i, p, free):
    ages[i, p] += 1


def _self_loop(adjacency, ages, i, p, free):
    adjacency[i, free] = i


def _repeat_neighbour(adjacency, ages, i, p, free):
    adjacency[i, free] = adjacency[i, p]


@pytest.mark.parametrize(
    ("edit", "fragment"),
    [
        (_set("schema_version", np.array(SCHEMA_VERSION + 1)), "schema version 2"),
        (_drop("schema_version"), "'schema_version'"),
        (_set("format", np.array("something.else")), "'format'"),
        (_drop("pda.connection_weights_"), "missing array 'pda.connection_weights_'"),
        (_drop("geometry.nodes_"), "missing array 'geometry.nodes_'"),
        (_set("pda.bias_weights_", lambda a: a.astype(np.int64)), "'pda.bias_weights_'.*float"),
        (_set("pda.bias_weights_", lambda a: a[:-1]), "'pda.bias_weights_' has size"),
        (_set("pda.directions_", lambda a: a[:, :1]), "'pda.directions_' has size"),
        (_set("geometry.nodes_", lambda a: a[None]), "'geometry.nodes_' must have 2"),
        (_with_nan("pda.connection_weights_"), "'pda.connection_weights_' contains non"),
        (_with_nan("geometry.nodes_"), "'geometry.nodes_' contains non-finite"),
        (_set("pda.src_", lambda a: a + 10_000), "'pda.src_' holds indices"),
        (_set("lateral.adjacency_", lambda a: a - 5), "'lateral.adjacency_' holds indices"),
        (_set("pda.indptr_", lambda a: a[::-1].copy()), "'pda.indptr_' is not a valid CSR"),
        (_set("pda.nodes_", lambda a: a + 1.0), "'pda.nodes_' differs"),
        (_set("hyperparameters", np.array("{not json")), "'hyperparameters' is not valid JSON"),
        (_set("hyperparameters", np.array(json.dumps({"n_nodes": 30, "colour": 1}))),
         "bad hyperparameters"),
        (_set("state", np.array(json.dumps({"phase": "pda"}))), "bad hyperparameters or state"),
        (_set("pda.velocity_scale_", np.array(-1.0)), "'pda.velocity_scale_' must be > 0"),
        (_adjacency_edit(_drop_one_direction), "'lateral.adjacency_' is not symmetric"),
        (_adjacency_edit(_age_one_direction), "'lateral.adjacency_ages_' must hold the same"),
        (_adjacency_edit(_self_loop), "'lateral.adjacency_' connects node .* to itself"),
        (_adjacency_edit(_repeat_neighbour), "'lateral.adjacency_' lists node .* twice"),
        (_set("geometry.nodes_", lambda a: a.astype(np.float32)),
         "'geometry.nodes_' must have dtype float64, found float32"),
        (_set("lateral.adjacency_", lambda a: a.astype(np.int32)),
         "'lateral.adjacency_' must have dtype int64, found int32"),
    ],
    ids=["version", "no-version", "format", "missing-weights", "missing-nodes",
         "dtype", "shape-rows", "shape-dim", "ndim", "nan-weights", "nan-nodes",
         "src-range", "adjacency-range", "indptr", "nodes-mismatch", "bad-json",
         "unknown-hyperparameter", "state-keys", "velocity-scale", "adjacency-one-way",
         "adjacency-ages-differ", "adjacency-self-loop", "adjacency-repeated",
         "float32-nodes", "int32-adjacency"],
)
def test_bad_file_table(saved, edit, fragment):
    arrays = _arrays(saved)
    edit(arrays)
    _rewrite(saved, arrays)
    with pytest.raises(ModelFileError, match=fragment):
        load_network(saved)


def test_not_a_model_file(tmp_path):
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"this is not a zip file")
    with pytest.raises(ModelFileError, match="not an .npz archive") as caught:
        load_network(junk)
    assert str(junk) in str(caught.value) and "pickle" not in str(caught.value)
    plain_npy = tmp_path / "array.npy"  # a NumPy file, but not an archive
    np.save(plain_npy, np.arange(3))
    with pytest.raises(ModelFileError, match="not an .npz archive"):
        load_network(plain_npy)
    with pytest.raises(FileNotFoundError, match="no such model file"):
        load_network(tmp_path / "absent.npz")
    pickled = tmp_path / "pickled.npz"
    with open(pickled, "wb") as handle:
        np.savez(handle, schema_version=np.array([{"a": 1}], dtype=object))
    with pytest.raises(ModelFileError):
        load_network(pickled)


def test_file_holds_no_pickles(saved):
    with zipfile.ZipFile(saved) as archive:
        names = archive.namelist()
    assert "schema_version.npy" in names
    for value in _arrays(saved).values():  # np.load(allow_pickle=False) succeeded
        assert value.dtype != object
