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


def test_evaluate_writes_the_documented_json(uninterrupted, tmp_path):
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
    for path in data["figures"]:
        assert (figures / path.split("/")[-1]).stat().st_size > 1000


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


@pytest.mark.parametrize("at", [2, 5], ids=["during-development", "during-pda-learning"])
def test_interrupted_and_resumed_training_equals_uninterrupted(uninterrupted, tmp_path,
                                                               monkeypatch, at):
    out = tmp_path / "model.npz"
    monkeypatch.setattr(train_module, "_train_batch", _Interrupt(at))
    assert main(TRAIN + ["--out", str(out)]) == 130
    with np.load(out, allow_pickle=False) as data:
        state = json.loads(str(data["training"]))
    # The interrupted batch is not in the checkpoint: nothing half-learned is saved.
    assert state["samples_done"] == (at - 1) * 500 and not state["complete"]
    monkeypatch.undo()
    assert main(TRAIN + ["--out", str(out), "--resume"]) == 0
    full, resumed = _arrays(uninterrupted), _arrays(out)
    assert full.keys() == resumed.keys()
    for key in full:
        np.testing.assert_array_equal(resumed[key], full[key], err_msg=key)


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


def test_resume_refuses_a_different_seed(uninterrupted, tmp_path, capsys):
    out = tmp_path / "copy.npz"
    out.write_bytes(uninterrupted.read_bytes())
    argv = [a if a != "3" else "4" for a in TRAIN]
    assert main(argv + ["--out", str(out), "--resume"]) == 2
    assert "--seed" in capsys.readouterr().err


def test_evaluate_errors(tmp_path, capsys):
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"nope")
    assert main(["evaluate", str(junk), "--json", str(tmp_path / "e.json")]) == 2
    assert "not a readable .npz" in capsys.readouterr().err
    assert main(["evaluate", str(tmp_path / "absent.npz"), "--json", "-"]) == 2
    assert "no such model file" in capsys.readouterr().err
