"""``pda-net simulate``: the trajectory it writes, and the errors it gives for bad input."""

import json

import numpy as np
import pytest

import sim
from pda_net.cli import main


def _run(tmp_path, *argv, output="run.npz"):
    path = tmp_path / output
    code = main(["simulate", *argv, "--quiet", "--output", str(path)])
    return code, path


def test_npz_trajectory_matches_the_library(tmp_path):
    # The CLI is a front door over sim.simulate: the same closed loop, to the last bit.
    code, path = _run(tmp_path, "--plant", "bioreactor", "--controller", "sds",
                      "--model-param", "gamma=0.528", "--target", "0.1737", "0.7978",
                      "--duration", "20")
    assert code == 0
    loaded = sim.SimulationResult.load(path)
    model = sim.BioreactorPhiHat(sim.BioreactorParams(gamma=0.528))
    controller = sim.FirstOrderSDS(model, sim.LinearSpeedField([0.1737, 0.7978], 0.3), 1.0)
    direct = sim.simulate(sim.Bioreactor(), controller, [0.1237, 0.8760], 20.0,
                          control_period=0.5, sensor="finite_difference")
    assert loaded.status == "completed"
    assert loaded.state.shape == (2001, 2) and loaded.control.shape == (2001, 2)
    np.testing.assert_array_equal(loaded.t, direct.t)
    np.testing.assert_array_equal(loaded.state, direct.state)
    np.testing.assert_array_equal(loaded.control, direct.control)


def test_json_trajectory_of_the_perturbed_arm(tmp_path):
    code, path = _run(tmp_path, "--plant", "arm", "--preset", "perturbed", "--controller",
                      "arm-sds", "--control-period", "0.05", output="run.json")
    assert code == 0
    data = json.loads(path.read_text())
    state = np.array(data["state"])
    assert state.shape == (2001, 6) and np.array(data["control"]).shape == (2001, 3)
    # the project gains bring even the doubled-mass arm to θd (see sim.experiments._arm)
    np.testing.assert_allclose(state[-1, :3], [0.1044, 1.1156, 0.6828], atol=1e-3)
    # the control is held for 5 steps of 0.01 s
    control = np.array(data["control"])[:100]
    assert np.all(control[1:5] == control[0])


def test_open_loop_constant_control_is_held(tmp_path):
    code, path = _run(tmp_path, "--plant", "bioreactor", "--controller", "none", "--control",
                      "1.0652", "0.0004", "--duration", "5")
    assert code == 0
    loaded = sim.SimulationResult.load(path)
    assert np.all(loaded.control == [1.0652, 0.0004])


def test_param_overrides_reach_the_plant(tmp_path):
    # a weightless, frictionless arm at rest under zero torque stays exactly where it is
    code, path = _run(tmp_path, "--plant", "arm", "--controller", "none", "--param", "g=0",
                      "--param", "k=0", "--duration", "1")
    assert code == 0
    loaded = sim.SimulationResult.load(path)
    np.testing.assert_array_equal(loaded.state, np.tile(loaded.state[0], (101, 1)))


def test_stop_tolerance_ends_the_run(tmp_path):
    code, path = _run(tmp_path, "--plant", "arm", "--controller", "sds", "--stop-tolerance",
                      "0.05")
    assert code == 0
    loaded = sim.SimulationResult.load(path)
    assert loaded.status == "reached" and loaded.t_final < 20.0


def test_diverging_run_exits_1_and_still_writes(tmp_path):
    code, path = _run(tmp_path, "--plant", "arm", "--controller", "sds", "--feedback-gain",
                      "1e5", "--duration", "5")
    assert code == 1
    loaded = sim.SimulationResult.load(path)
    assert loaded.status == "diverged" and loaded.t_final < 5.0
    assert np.all(np.isfinite(loaded.state))


BAD_INPUT = [
    (["--plant", "arm", "--param", "X=3"], "unknown parameter 'X'"),
    (["--plant", "arm", "--param", "M2"], "NAME=VALUE"),
    (["--plant", "arm", "--param", "M2=heavy"], "not a number"),
    # the parameters' own range checks, naming the option that set the parameter
    (["--plant", "arm", "--param", "M2=-1"], "--param: M2 must be > 0"),
    (["--plant", "arm", "--model-param", "M2=-1"], "--model-param: M2 must be > 0"),
    (["--plant", "arm", "--model-param", "k=nan"], "must be finite"),
    (["--plant", "bioreactor", "--preset", "perturbed"], "--preset is for the arm only"),
    (["--plant", "bioreactor", "--controller", "computed-torque"], "for the arm only"),
    (["--plant", "bioreactor", "--initial", "0.1", "0.2", "0.3"], "--initial takes 2"),
    (["--plant", "arm", "--initial", "0.1", "0.2"], "--initial takes 3 or 6"),
    (["--plant", "arm", "--target", "0.1", "inf", "0.2"], "--target must be finite"),
    (["--plant", "bioreactor", "--control-period", "0.033"],
     "--control-period 0.033 must be a whole multiple of --step 0.01"),
    (["--plant", "arm", "--control-period", "0.015"],
     "--control-period 0.015 must be a whole multiple of --step 0.01"),
    (["--plant", "bioreactor", "--step", "0.03"],
     "the bioreactor's default --control-period 0.5 must be a whole multiple of --step 0.03"),
    (["--plant", "bioreactor", "--step", "0"], "--step must be finite and > 0"),
    (["--plant", "arm", "--control-period", "1e10", "--step", "1e-300"],  # ratio past 1e308
     "--control-period 1e+10 must be a whole multiple of --step 1e-300"),
    (["--plant", "arm", "--duration", "-1"], "--duration must be finite and > 0"),
    (["--plant", "arm", "--feedback-gain", "nan"], "--feedback-gain must be finite"),
    (["--plant", "arm", "--controller", "sds", "--control", "1", "2", "3"],
     "--control is the constant control"),
    (["--plant", "arm", "--controller", "none", "--control", "1", "2"], "--control takes 3"),
    (["--plant", "bioreactor", "--velocity-gain", "2"], "--velocity-gain has no meaning"),
    (["--plant", "arm", "--controller", "computed-torque", "--feedback-gain", "2"],
     "--feedback-gain has no meaning"),
    (["--plant", "arm", "--noise-std", "0.1"], "needs --seed"),
    (["--plant", "bioreactor", "--stop-tolerance", "0.1"], "for the arm only"),
    (["--plant", "arm", "--output", "run.csv"], "must end in .npz or .json"),
    (["--plant", "bioreactor", "--controller", "sds", "--target", "0", "0.5"],
     "--target [0.0, 0.5] is outside the model's domain"),
]


@pytest.mark.parametrize("argv, fragment", BAD_INPUT,
                         ids=[" ".join(a[2:]) or a[1] for a, _ in BAD_INPUT])
def test_bad_input_is_a_clear_error(argv, fragment, capsys):
    assert main(["simulate", *argv]) == 2
    assert fragment in capsys.readouterr().err


def test_summary_says_the_outcome_once(capsys):
    assert main(["simulate", "--plant", "arm", "--duration", "1"]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first == "arm / sds: completed 100 steps; t_final = 1 s"


@pytest.mark.parametrize("argv", [["--plant", "moon"], ["--plant", "arm", "--controller",
                                                         "pid"], []],
                         ids=["unknown plant", "unknown controller", "no plant"])
def test_unknown_names_are_refused_by_the_parser(argv):
    with pytest.raises(SystemExit) as raised:
        main(["simulate", *argv])
    assert raised.value.code == 2
