"""``pda-net train`` / ``pda-net evaluate``: outputs, interrupt and resume, errors."""

import json

import numpy as np
import pytest

import pda_net.cli._train as train_module
from pda_net.cli import main

# Small but past the development phase: 30 nodes develop on 1800 samples, the PDA map learns
# from the remaining 2200.
TRAIN = ["train", "--plant", "bioreactor", "--nodes", "30", "--samples", "4000", "--seed",
         "3", "--batch-size", "500", "--no-progress"]


def _arrays(path):
    with np.load(path, allow_pickle=False) as data:
        return {key: data[key] for key in data.files if key != "training"}


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("full") / "model.npz"
    assert main(TRAIN + ["--out", str(out)]) == 0
    return out


def test_evaluate_writes_the_documented_json(uninterrupted, tmp_path, monkeypatch):
    import matplotlib.figure

    labels = {}  # figure file -> the (x, y) labels of its axes
    save = matplotlib.figure.Figure.savefig

    def recording(figure, path, *args, **kwargs):
        labels[str(path).split("/")[-1]] = [(ax.get_xlabel(), ax.get_ylabel())
                                            for ax in figure.axes if ax.get_label() != "<colorbar>"]
        return save(figure, path, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", recording)
    report = tmp_path / "eval.json"
    figures = tmp_path / "figs"
    code = main(["evaluate", str(uninterrupted), "--json", str(report), "--out", str(figures),
                 "--quick", "--heldout", "300"])
    assert code == 0
    data = json.loads(report.read_text())
    types = {"nodes": int, "edges": int, "quantization_error": float,
             "delaunay_agreement": float, "phi_relative_error_median": float,
             "phi_relative_error_p90": float, "sign_proper_fraction": float}
    for key, kind in types.items():
        assert isinstance(data[key], kind), key
    assert data["nodes"] == 30 and data["edges"] > 0
    for key in ("delaunay_agreement", "sign_proper_fraction"):
        assert 0.0 <= data[key] <= 1.0
    assert 0.0 <= data["phi_relative_error_median"] <= data["phi_relative_error_p90"]
    curves = data["learning_curves"]
    assert len(curves["samples"]["n"]) == len(curves["samples"]["median"]) >= 2
    assert all(p.endswith(".png") for p in data["figures"])
    names = {path.split("/")[-1] for path in data["figures"]}
    # Â against A, the learned nodes/graph with activity map, speed field and path, curves
    assert names == {"bioreactor_A_hat.png", "bioreactor_network.png",
                     "bioreactor_learning_curves.png"}
    for path in data["figures"]:
        assert (figures / path.split("/")[-1]).stat().st_size > 1000
    # the network's panels are drawn in the bioreactor's own coordinates
    assert labels["bioreactor_network.png"]
    assert all(pair == ("c1 (cell mass)", "c2 (substrate)")
               for pair in labels["bioreactor_network.png"])


class _Interrupt:
    """Raise KeyboardInterrupt in the middle of the ``at``-th batch (after its work)."""

    def __init__(self, at):
        self.at = at
        self.calls = 0
        self.original = train_module._train_batch

    def __call__(self, network, exploration, n):
        self.calls += 1
        self.original(network, exploration, n)
        if self.calls == self.at:
            raise KeyboardInterrupt


# Resuming needs only --out: every other setting defaults to the checkpoint's (and repeating
# them unchanged is accepted).
RESUME_ONLY = ["train", "--resume", "--no-progress"]


@pytest.mark.parametrize("resume_argv", [RESUME_ONLY, TRAIN + ["--resume"]],
                         ids=["resume-alone", "options-repeated"])
@pytest.mark.parametrize("at", [2, 5], ids=["during-development", "during-pda-learning"])
def test_interrupted_and_resumed_training_equals_uninterrupted(uninterrupted, tmp_path,
                                                               monkeypatch, at, resume_argv):
    out = tmp_path / "model.npz"
    monkeypatch.setattr(train_module, "_train_batch", _Interrupt(at))
    assert main(TRAIN + ["--out", str(out)]) == 130
    with np.load(out, allow_pickle=False) as data:
        state = json.loads(str(data["training"]))
    # The interrupted batch is not in the checkpoint: nothing half-learned is saved.
    assert state["samples_done"] == (at - 1) * 500 and not state["complete"]
    monkeypatch.undo()
    assert main(resume_argv + ["--out", str(out)]) == 0
    full, resumed = _arrays(uninterrupted), _arrays(out)
    assert full.keys() == resumed.keys()
    for key in full:
        np.testing.assert_array_equal(resumed[key], full[key], err_msg=key)
    with np.load(out, allow_pickle=False) as data:
        state = json.loads(str(data["training"]))
    assert state["n_samples"] == 4000 and state["complete"]


def test_resume_with_more_samples_equals_one_longer_run(uninterrupted, tmp_path):
    # 4000 samples are 8 whole batches of 500, so 8 + 2 batches are the batches of a single
    # 5000-sample run: the continued model must be that run's, bit for bit.
    longer = tmp_path / "longer.npz"
    argv = [a if a != "4000" else "5000" for a in TRAIN]
    assert main(argv + ["--out", str(longer)]) == 0
    continued = tmp_path / "continued.npz"
    continued.write_bytes(uninterrupted.read_bytes())
    assert main(RESUME_ONLY + ["--out", str(continued), "--samples", "5000"]) == 0
    want, got = _arrays(longer), _arrays(continued)
    assert want.keys() == got.keys()
    for key in want:
        np.testing.assert_array_equal(got[key], want[key], err_msg=key)
    assert not np.array_equal(want["pda.connection_weights_"],
                              _arrays(uninterrupted)["pda.connection_weights_"])


def test_checkpoints_are_written_while_training(tmp_path, monkeypatch):
    out = tmp_path / "model.npz"
    monkeypatch.setattr(train_module, "_train_batch", _Interrupt(7))
    assert main(TRAIN + ["--out", str(out), "--checkpoint-every", "1000"]) == 130
    with np.load(out, allow_pickle=False) as data:
        assert json.loads(str(data["training"]))["samples_done"] == 3000


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["--out", "{tmp}/none.npz", "--resume"], "no checkpoint"),
        (["--out", "{tmp}/m.npz", "--nodes", "2"], "--nodes"),
        (["--out", "{tmp}/m.npz", "--samples", "1000"], "nothing for the PDA map"),
        (["--out", "{tmp}/m.npz", "--batch-size", "0"], "--batch-size"),
    ],
    ids=["resume-missing", "nodes", "samples", "batch-size"],
)
def test_train_errors(tmp_path, capsys, argv, fragment):
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    assert main(TRAIN + argv) == 2
    assert fragment in capsys.readouterr().err


def test_fresh_run_needs_a_plant(tmp_path, capsys):
    assert main(["train", "--out", str(tmp_path / "m.npz"), "--no-progress"]) == 2
    assert "--plant is required" in capsys.readouterr().err
    assert not (tmp_path / "m.npz").exists()


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["--nodes", "50"], "--nodes 50 conflicts"),
        (["--plant", "arm"], "--plant arm conflicts"),
        (["--seed", "4"], "--seed 4 conflicts"),
        (["--batch-size", "250"], "--batch-size 250 conflicts"),
        # 30 nodes develop on 60 x 30 = 1800 samples; another length contradicts that.
        (["--geometry-samples", "2000"], "--geometry-samples 2000 conflicts"),
        (["--samples", "3000"], "more than --samples 3000"),
    ],
    ids=["nodes", "plant", "seed", "batch-size", "geometry-samples", "samples-below-done"],
)
def test_resume_rejects_settings_that_contradict_the_checkpoint(uninterrupted, tmp_path,
                                                                capsys, argv, fragment):
    out = tmp_path / "copy.npz"
    out.write_bytes(uninterrupted.read_bytes())
    assert main(RESUME_ONLY + ["--out", str(out)] + argv) == 2
    assert fragment in capsys.readouterr().err
    assert out.read_bytes() == uninterrupted.read_bytes()  # the checkpoint is untouched


def test_resume_of_a_finished_model_says_nothing_is_left(uninterrupted, tmp_path, capsys):
    out = tmp_path / "copy.npz"
    out.write_bytes(uninterrupted.read_bytes())
    assert main(RESUME_ONLY + ["--out", str(out)]) == 0
    assert capsys.readouterr().out.startswith(
        f"nothing left to train: {out} has seen all --samples 4000")
    assert out.read_bytes() == uninterrupted.read_bytes()


def test_resume_accepts_the_stored_geometry_samples_spelled_out(uninterrupted, tmp_path):
    # The file stores geometry_samples=None; 1800 is its effective value, so no conflict.
    out = tmp_path / "copy.npz"
    out.write_bytes(uninterrupted.read_bytes())
    assert main(RESUME_ONLY + ["--out", str(out), "--geometry-samples", "1800"]) == 0
    want, got = _arrays(uninterrupted), _arrays(out)
    assert want.keys() == got.keys()
    for key in want:
        np.testing.assert_array_equal(got[key], want[key], err_msg=key)


def test_evaluate_errors(tmp_path, capsys):
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"nope")
    assert main(["evaluate", str(junk), "--json", str(tmp_path / "e.json")]) == 2
    assert f"{junk}: not an .npz archive" in capsys.readouterr().err
    assert main(["evaluate", str(tmp_path / "absent.npz"), "--json", "-"]) == 2
    assert "no such model file" in capsys.readouterr().err


def test_evaluate_refuses_a_plant_the_model_was_not_trained_on(uninterrupted, tmp_path,
                                                               capsys):
    report = tmp_path / "e.json"
    assert main(["evaluate", str(uninterrupted), "--json", str(report), "--plant", "arm",
                 "--no-curves"]) == 2
    assert (f"--plant arm conflicts with the model {uninterrupted}, which was trained on the "
            "bioreactor") in capsys.readouterr().err
    # a model file without a training state does not name its plant: the state dimension
    # still tells the bioreactor (2-D) from the arm (3-D)
    from pda_net._io import load_network, save_network

    bare = save_network(load_network(uninterrupted), tmp_path / "bare.npz")
    assert main(["evaluate", str(bare), "--json", str(report), "--plant", "arm",
                 "--no-curves"]) == 2
    assert "--plant arm: the model" in capsys.readouterr().err
    assert not report.exists()
