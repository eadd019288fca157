"""``pda-net``: output options are checked before any work, by one rule for every subcommand.

An output file must not be a directory and its folder must exist; a figure folder must not be
a file and is created only if its parent exists (see ``pda_net.cli._paths``).
"""

import json

import pytest

import pda_net.cli._train as train_module
from pda_net.cli import main


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    # past the development phase (10 nodes develop on 600 samples)
    path = tmp_path_factory.mktemp("model") / "bio.npz"
    assert main(["train", "--plant", "bioreactor", "--nodes", "10", "--samples", "1000",
                 "--batch-size", "500", "--no-progress", "--out", str(path)]) == 0
    return path


@pytest.fixture
def no_work(monkeypatch):
    """Every subcommand's work fails the test if it starts (the checks must come first)."""
    import planners
    import sim
    import sim.experiments
    from pda_net import _evaluation

    def started(*args, **kwargs):
        raise AssertionError("the work started before the output options were checked")

    monkeypatch.setattr(train_module, "_train_batch", started)
    monkeypatch.setattr(sim, "simulate", started)
    monkeypatch.setattr(planners, "solve_activity", started)
    for name in ("run_arm_experiment", "run_bioreactor_experiment", "run_lambda_sweep"):
        monkeypatch.setattr(sim.experiments, name, started)
    monkeypatch.setattr(_evaluation, "evaluate_network", started)


TRAIN = ["train", "--plant", "arm", "--nodes", "20", "--samples", "3000", "--no-progress"]
SIMULATE = ["simulate", "--plant", "arm", "--duration", "1"]
REPRODUCE = ["reproduce", "arm", "--quick", "--no-progress"]

# {tmp}/dir, {tmp}/dir.npz, {tmp}/dir.png, {tmp}/dir.json are directories, {tmp}/file and
# {tmp}/file.png files; {tmp}/missing does not exist.
BAD_OUTPUTS = [
    (TRAIN + ["--out", "{tmp}/dir"], "--out: {tmp}/dir is a directory"),
    (TRAIN + ["--out", "{tmp}/missing/m.npz"], "--out: directory of {tmp}/missing/m.npz does "
                                               "not exist"),
    (TRAIN + ["--out", "{tmp}/file/m.npz"], "--out: {tmp}/file is not a directory"),
    (SIMULATE + ["--output", "{tmp}/dir.npz"], "--output: {tmp}/dir.npz is a directory"),
    (SIMULATE + ["--output", "{tmp}/missing/r.npz"], "--output: directory of"),
    (["plan", "--maze", "16", "--out", "{tmp}/dir.png"], "--out: {tmp}/dir.png is a directory"),
    (["plan", "--maze", "16", "--json", "{tmp}/dir.json"], "--json: {tmp}/dir.json is a "
                                                           "directory"),
    (["plan", "--maze", "16", "--out", "{tmp}/missing/plan.png"], "--out: directory of"),
    (REPRODUCE + ["--no-figures", "--json", "{tmp}/dir.json"], "--json: {tmp}/dir.json is a "
                                                               "directory"),
    (REPRODUCE + ["--no-figures", "--json", "{tmp}/missing/x.json"], "--json: directory of"),
    (REPRODUCE + ["--out", "{tmp}/file.png"], "--out: {tmp}/file.png exists and is not a "
                                              "directory"),
    (REPRODUCE + ["--out", "{tmp}/missing/figs"], "--out: directory of {tmp}/missing/figs "
                                                  "does not exist"),
    # a file in the figure folder is fine, in a folder below it not
    (REPRODUCE + ["--out", "{tmp}/figs", "--json", "{tmp}/figs/sub/x.json"],
     "--json: directory of"),
    (["evaluate", "{model}", "--json", "{tmp}/dir", "--no-curves"], "--json: {tmp}/dir is a "
                                                                    "directory"),
    (["evaluate", "{model}", "--json", "{tmp}/missing/e.json", "--no-curves"],
     "--json: directory of {tmp}/missing/e.json does not exist"),
    (["evaluate", "{model}", "--json", "{tmp}/e.json", "--out", "{tmp}/file", "--no-curves"],
     "--out: {tmp}/file exists and is not a directory"),
    (["evaluate", "{model}", "--json", "{tmp}/e.json", "--out", "{tmp}/missing/figs",
      "--no-curves"], "--out: directory of"),
]


IDS = ["train-out-dir", "train-out-no-folder", "train-out-folder-is-file",
       "simulate-output-dir", "simulate-output-no-folder", "plan-out-dir", "plan-json-dir",
       "plan-out-no-folder", "reproduce-json-dir", "reproduce-json-no-folder",
       "reproduce-out-is-file", "reproduce-out-no-parent", "reproduce-json-below-out",
       "evaluate-json-dir", "evaluate-json-no-folder", "evaluate-out-is-file",
       "evaluate-out-no-parent"]


@pytest.mark.parametrize(("argv", "fragment"), BAD_OUTPUTS, ids=IDS)
def test_bad_outputs_are_refused_before_the_work(tmp_path, model, no_work, capsys, argv,
                                                 fragment):
    for name in ("dir", "dir.npz", "dir.png", "dir.json"):
        (tmp_path / name).mkdir()
    for name in ("file", "file.png"):
        (tmp_path / name).write_text("")
    before = sorted(p.name for p in tmp_path.iterdir())

    def fill(text):
        return text.replace("{tmp}", str(tmp_path)).replace("{model}", str(model))

    assert main([fill(a) for a in argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and fill(fragment) in err, err
    assert err.startswith(f"pda-net {argv[0]}: error: --")
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing created


def test_json_may_go_into_the_figure_folder_it_creates(tmp_path):
    # the README's first command on a fresh checkout: the JSON lands in the new figure folder
    figures = tmp_path / "out"
    assert main(REPRODUCE + ["--quiet", "--out", str(figures), "--json",
                             str(figures / "arm.json")]) == 0
    assert len(json.loads((figures / "arm.json").read_text())["runs"]) == 16
    assert any(figures.glob("*.png"))


def test_evaluate_creates_its_figure_folder_with_the_json_inside(tmp_path, model):
    figures = tmp_path / "figs"
    assert main(["evaluate", str(model), "--json", str(figures / "e.json"), "--out",
                 str(figures), "--no-curves", "--heldout", "100"]) == 0
    assert json.loads((figures / "e.json").read_text())["nodes"] == 10
    assert (figures / "bioreactor_A_hat.png").stat().st_size > 0
