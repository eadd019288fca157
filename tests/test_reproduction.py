"""The claims of Section 3 of the paper, checked through the functions ``pda-net reproduce``
calls (quick protocol where it differs) and through the CLI itself.

Each tolerance says where it comes from: the paper's rounding, a linear-theory prediction, or
an oracle computed independently of the simulation (a fixed point solved with scipy).
"""

import json

import numpy as np
import pytest
from scipy.optimize import fsolve, least_squares

import sim
from sim.experiments import (
    ARM_HORIZON,
    ARM_START,
    ARM_TARGET,
    GAINS,
    BioreactorProtocol,
    arm_controller,
    bioreactor_open_loop,
    hopf_control,
    open_loop_eigenvalues,
    run_arm_experiment,
    run_bioreactor_experiment,
    run_lambda_sweep,
    sds_linearisation,
)

FEED = 0.0004


@pytest.fixture(scope="module")
def bioreactor():
    return run_bioreactor_experiment(quick=True)


@pytest.fixture(scope="module")
def arm():
    return run_arm_experiment(quick=True)


@pytest.fixture(scope="module")
def sweep():
    return run_lambda_sweep(quick=True)


# ---------------------------------------------------------------------------------------
# bioreactor: open loop and the Hopf bifurcation


def test_hopf_point_is_the_papers():
    # The paper gives u = 0.829 to three decimals: the ODE's bifurcation must round to it.
    assert abs(hopf_control(FEED) - 0.829) < 5e-4


@pytest.mark.parametrize("side, sign", [("below", -1.0), ("above", +1.0)])
def test_focus_changes_stability_at_the_hopf_point(side, sign):
    u_h = hopf_control(FEED)
    eigenvalues = open_loop_eigenvalues(u_h + sign * 0.01, FEED)
    # a focus: complex pair (|Im| ~ 1.75 rad/s, far from zero), stable below, unstable above
    assert np.all(np.abs(eigenvalues.imag) > 1.0)
    assert np.sign(eigenvalues.real.max()) == sign


def test_cycle_grows_from_zero_at_the_hopf_point(bioreactor):
    scan = bioreactor.scan
    below = scan.controls < bioreactor.hopf_u
    # below: the RK4 orbit decays at Re λ ≈ −0.008 1/s; over 1000 s from 2e-4 that leaves
    # ~5e-8, so 1e-5 is far from both the decayed and a cycle's (> 1e-2) amplitude
    assert np.all(scan.amplitudes[below] < 1e-5)
    # above: a cycle whose amplitude grows with u ...
    assert np.all(np.diff(scan.amplitudes[~below]) > 0)
    assert np.all(scan.amplitudes[~below] > 1e-2)
    # ... from zero at u_H, as sqrt(u − u_H) (supercritical): amplitude² extrapolates to u_H.
    # The next order of the normal form bends the line by O((u − u_H)²); over a 0.02-wide fit
    # range that moves the root by well under 10 % of the range, 0.002.
    assert abs(scan.fitted_hopf_u - bioreactor.hopf_u) < 2e-3


def test_euler_step_moves_the_simulated_bifurcation():
    # Between the Euler map's Hopf point (~0.813 at h = 0.01) and the ODE's (0.829), Euler
    # grows an orbit that RK4 lets decay: Fig. 4 is drawn with the paper's Euler.
    protocol = BioreactorProtocol()
    u_euler = hopf_control(FEED, step=protocol.step)
    u_ode = hopf_control(FEED)
    assert u_euler < u_ode - 0.01
    u = 0.5 * (u_euler + u_ode)
    euler = bioreactor_open_loop([u, FEED], protocol, 600.0, integrator="euler")
    rk4 = bioreactor_open_loop([u, FEED], protocol, 600.0, integrator="rk4")
    assert euler.growth > 1.0 > rk4.growth


def test_fig4_stable_focus_and_limit_cycle(bioreactor):
    stable, unstable = bioreactor.open_loop
    assert stable.eigenvalues.real.max() < 0 < unstable.eigenvalues.real.max()
    # Stable focus: under Euler the orbit decays at Re λ + h|λ|²/2 ≈ −0.011 1/s, i.e. by
    # ~0.27 over the 120 s of the quick run; 0.5 leaves room for the revolution windows.
    assert stable.growth < 0.5
    # Limit cycle: the orbit leaves the 1e-4 neighbourhood and settles on a bounded cycle
    # (amplitude ~0.2, far inside 0 < c2 < 1).
    assert unstable.result.status == "completed"
    assert unstable.growth > 100
    assert 0.05 < unstable.final_amplitude < 0.5


def test_fig4_tick_labels_do_not_run_into_each_other(bioreactor):
    """On the 3-D panels no two tick labels shown on an axis overlap.

    The stable focus spirals in a box ~1e-4 wide in c1, where matplotlib's default locator
    printed ten five-digit ticks along a foreshortened axis."""
    from itertools import combinations

    from sim.experiments._figures import _pyplot, plot_bioreactor_open_loop

    fig = plot_bioreactor_open_loop(bioreactor)
    try:
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        panels = [ax for ax in fig.axes if ax.name == "3d"]
        assert len(panels) == 2
        for ax in panels:
            for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
                lo, hi = sorted(axis.get_view_interval())
                shown = [tick.label1 for tick in axis.get_major_ticks()
                         if lo <= tick.get_loc() <= hi and tick.label1.get_visible()
                         and tick.label1.get_text()]
                assert len(shown) >= 2, axis.label.get_text()
                for a, b in combinations(shown, 2):
                    assert not a.get_window_extent(renderer).overlaps(
                        b.get_window_extent(renderer)), (ax.get_title(), a.get_text(),
                                                         b.get_text())
    finally:
        _pyplot().close(fig)


# ---------------------------------------------------------------------------------------
# bioreactor: closed loop (Figs. 5 and 6)


@pytest.mark.parametrize("case", ["ideal", "imperfect_feedback"])
def test_sds_ends_each_phase_within_a_tenth_of_a_percent(bioreactor, case):
    for errors in bioreactor.cases[case].final_error_percent():
        assert np.all(np.abs(errors) < 0.1)


def test_phase_two_continues_the_integrator_of_phase_one(bioreactor):
    first, second = bioreactor.cases["imperfect_feedback"].results
    # the wrong model needs a standing correction w ≈ Φ(c*, 0) − Φ̂(c*, 0) (~0.12 in u) ...
    assert np.linalg.norm(first.integrator[-1]) > 0.05
    # ... which phase 2 starts from; at rest the last update of phase 1 changes it by
    # ΛT |Φ̂(c, v) − Φ̂(c, ċ)| ~ 1e-6 at most
    np.testing.assert_allclose(second.integrator[0], first.integrator[-1], atol=1e-5)


def _feedforward_fixed_point(target, protocol):
    """Where u = Φ̂(c, v(c)) leaves the true plant at rest: λ (c* − c) = f̂(c) − f(c)."""
    true = protocol.params
    model = true.replace(gamma=true.gamma * protocol.model_gamma_factor)

    def residual(c):
        return (protocol.speed_gain * (target - c) - sim.bioreactor_drift(c, model)
                + sim.bioreactor_drift(c, true))

    # bounded to the physical box 0 < c1, 0 < c2 < 1 (beyond c2 = 1 + β lies the pole of
    # Eq. 9 and an unphysical second root)
    solution = least_squares(residual, target, bounds=([1e-6, 0.0], [1.0, 1.0]),
                             xtol=1e-15, ftol=1e-15, gtol=1e-15)
    assert np.max(np.abs(solution.fun)) < 1e-12
    return solution.x


def test_no_feedback_settles_where_the_wrong_model_puts_it(bioreactor):
    protocol = bioreactor.protocol
    case = bioreactor.cases["imperfect_no_feedback"]
    finals = case.summary()["final_state"]
    for target, final, errors in zip(protocol.targets, finals, case.final_error_percent(),
                                     strict=True):
        target = np.asarray(target)
        predicted = _feedforward_fixed_point(target, protocol)
        # the feed-forward loop converges at ~λ = 0.3 1/s: after 50 s it sits on its fixed
        # point to ~1e-6 relative; 1e-4 is the oracle's margin
        np.testing.assert_allclose(final, predicted, rtol=1e-4)
        # γ̂ = 1.1 γ shrinks the modelled growth exp(c2/γ̂) by ~15 % at c2 ≈ 0.8-0.9, and the
        # speed field, gain λ = 0.3, can only push back with λ (c* − c): an offset of
        # several per cent, far beyond the 0.1 % that SDS reaches.
        assert np.max(np.abs(errors)) > 1.0


@pytest.mark.parametrize("case", ["ideal", "imperfect_feedback"])
def test_controls_settle_on_the_ideal_equilibrium_controls(bioreactor, case):
    run = bioreactor.cases[case]
    summary = run.summary()
    for final_control, final_state, ideal in zip(summary["final_control"],
                                                 summary["final_state"],
                                                 summary["equilibrium_control"], strict=True):
        # at rest the control is the one that holds the present state, Φ(c, 0) ...
        holding = sim.bioreactor_equilibrium_control(np.asarray(final_state))
        np.testing.assert_allclose(final_control, holding, atol=2e-3)
        # ... and the state is the set point to 0.1 %; ‖∂Φ(c, 0)/∂c‖ ~ 10 turns that into
        # ~1e-3 of control
        np.testing.assert_allclose(final_control, ideal, atol=5e-3)


# ---------------------------------------------------------------------------------------
# arm (Figs. 7 and 8)


@pytest.mark.parametrize("period", [0.01, 0.05], ids=["fast", "slow"])
@pytest.mark.parametrize("arm_name", ["nominal", "perturbed"])
def test_sds_reaches_target_with_project_gains(arm, arm_name, period):
    run = arm.find("sds", arm_name, period, "project")
    assert run.reached
    assert run.final_error <= 1e-3


@pytest.mark.parametrize("feedforward_gain", [0.5, 0.7, 0.9])
@pytest.mark.parametrize("feedback_gain", [15.0, 20.0])
def test_project_gains_are_not_a_knife_edge(feedforward_gain, feedback_gain):
    gains = dict(GAINS["project"]["sds"], feedforward_gain=feedforward_gain,
                 feedback_gain=feedback_gain)
    for arm_name in ("nominal", "perturbed"):
        for period in (0.01, 0.05):
            plant = sim.Arm(getattr(sim.ArmParams, arm_name)())
            result = sim.simulate(plant, arm_controller("sds", gains),
                                  np.concatenate([ARM_START, np.zeros(3)]), ARM_HORIZON,
                                  control_period=period, sensor="finite_difference")
            assert np.max(np.abs(result.state[-1, :3] - ARM_TARGET)) <= 1e-3


def _computed_torque_rest_point(gains, params):
    """λf (M kp (θd − θ) + G(θ)) = G(θ) at rest: where computed torque with λf < 1 stops."""

    def residual(theta):
        inertia = sim.arm_inertia(theta, params)
        gravity = sim.arm_gravity(theta, params)
        return (gains["feedforward_gain"] * (gains["position_gain"] * inertia
                                             @ (ARM_TARGET - theta) + gravity) - gravity)

    return fsolve(residual, ARM_TARGET, xtol=1e-13)


def test_computed_torque_keeps_a_steady_error_with_a_perfect_model(arm):
    run = arm.find("computed_torque", "nominal", 0.01, "project")
    gains = GAINS["project"]["computed_torque"]
    assert gains["feedforward_gain"] < 1
    rest = _computed_torque_rest_point(gains, sim.ArmParams.nominal())
    # settled (the critically damped PD loop decays at ~4 1/s; after 20 s nothing is left)
    assert np.max(np.abs(run.result.state[-1, 3:])) < 1e-6
    np.testing.assert_allclose(run.final_theta, rest, atol=1e-6)
    assert run.final_error > 1e-2
    assert not run.reached


@pytest.mark.parametrize("arm_name", ["nominal", "perturbed"])
def test_computed_torque_does_not_reach_at_slow_sampling(arm, arm_name):
    run = arm.find("computed_torque", arm_name, 0.05, "project")
    assert run.result.t_final >= 20.0 - 1e-9
    assert not run.reached


def test_paper_gains_are_run_and_reported(arm):
    runs = [run for run in arm.runs if run.gains == "paper"]
    assert len(runs) == 8
    assert {(r.controller, r.arm, r.control_period) for r in runs} == {
        (c, a, p) for c in ("sds", "computed_torque") for a in ("nominal", "perturbed")
        for p in (0.01, 0.05)}
    # On the consistent arm gravity's negative stiffness (~100 N m/rad at joint 2) beats the
    # SDS stiffness of the paper's gains (λf λp M̂22 ≈ 17 N m/rad, Λ = 0.3): the arm falls.
    for run in runs:
        if run.controller == "sds":
            assert not run.reached
            assert run.final_error > 1.0


@pytest.mark.parametrize("arm_name", ["nominal", "perturbed"])
@pytest.mark.parametrize("gains, stable", [("paper", False), ("project", True)])
def test_why_the_paper_gains_fail_on_the_consistent_arm(gains, stable, arm_name):
    # Without any sampling, the SDS loop linearised at θd is unstable with the paper's gains
    # (gravity's negative stiffness wins) and stable with the project's: the failure of the
    # paper's gains is not an artefact of the control period or of the θ̈ sensor.
    assert (sds_linearisation(gains, arm_name).real.max() < 0) == stable


# ---------------------------------------------------------------------------------------
# the O(1/Λ) bound


def test_eventual_tracking_error_is_order_one_over_lambda(sweep):
    assert np.all(np.isfinite(sweep.rms_error))
    assert np.all(np.diff(sweep.rms_error) < 0)
    # e ≈ ḋ/(Λ + a) with a = O(ω, λ) ~ 0.1-0.3 1/s gives a local slope −Λ/(Λ + a), flatter
    # than −1 by a/Λ ≤ 0.15 at Λ = 2 and less above; the sampled loop's O(T) term flattens the
    # high end by a few per cent. Over Λ = 2 … 32 the fit stays within 0.1 of −1.
    assert abs(sweep.slope + 1.0) < 0.1


# ---------------------------------------------------------------------------------------
# the CLI


def _main(argv):
    from pda_net.cli import main

    return main(argv)


def test_cli_reproduce_bioreactor_json(tmp_path):
    out, path = tmp_path / "figs", tmp_path / "bio.json"
    assert _main(["reproduce", "bioreactor", "--quick", "--quiet", "--out", str(out),
                  "--json", str(path)]) == 0
    data = json.loads(path.read_text())
    assert set(data["cases"]) == {"ideal", "imperfect_feedback", "imperfect_no_feedback"}
    for name in ("ideal", "imperfect_feedback"):
        finals = np.array(data["cases"][name]["final_error_percent"])
        assert finals.shape == (2, 2)
        assert np.all(np.abs(finals) < 0.1)
    no_feedback = np.array(data["cases"]["imperfect_no_feedback"]["final_error_percent"])
    assert np.max(np.abs(no_feedback)) > 1.0
    assert abs(data["hopf"]["u"] - 0.829) < 5e-4
    assert sorted(p.name for p in out.glob("*.png")) == [
        "fig4_bioreactor_open_loop.png", "fig5_bioreactor_error.png",
        "fig6_bioreactor_controls.png"]


def test_cli_reproduce_arm_json(tmp_path):
    path = tmp_path / "arm.json"
    assert _main(["reproduce", "arm", "--quick", "--quiet", "--no-figures",
                  "--json", str(path)]) == 0
    data = json.loads(path.read_text())
    assert set(data["gains"]) == {"paper", "project"}
    assert len(data["runs"]) == 16
    keys = {"controller", "arm", "control_period", "gains", "reached", "time_to_reach",
            "final_theta", "final_error"}
    for run in data["runs"]:
        assert keys <= set(run)
        assert len(run["final_theta"]) == 3
        assert run["reached"] == (run["time_to_reach"] is not None)
        if run["gains"] == "project" and run["controller"] == "sds":
            assert run["reached"] and run["final_error"] <= 1e-3
        if run["controller"] == "computed_torque" and run["control_period"] == 0.05:
            assert not run["reached"]
    assert data["protocol"]["horizon"] == ARM_HORIZON


def test_cli_reproduce_json_dash_is_standard_output(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert _main(["reproduce", "arm", "--quick", "--no-figures", "--no-progress",
                  "--json", "-"]) == 0
    captured = capsys.readouterr()
    # stdout is exactly the JSON (the report went to stderr), and no file named "-" appeared
    assert len(json.loads(captured.out)["runs"]) == 16
    assert "sds" in captured.err and not (tmp_path / "-").exists()


def test_cli_reproduce_lambda_sweep_json(tmp_path):
    path = tmp_path / "sweep.json"
    assert _main(["reproduce", "lambda-sweep", "--quick", "--quiet", "--out",
                  str(tmp_path), "--json", str(path)]) == 0
    data = json.loads(path.read_text())
    assert len(data["rms_error"]) == len(data["feedback_gains"]) >= 4
    assert abs(data["fitted_slope"] + 1.0) < 0.1
    assert (tmp_path / "lambda_sweep.png").stat().st_size > 0


def test_demo_runs_in_quick_mode(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    demo = Path(__file__).resolve().parents[1] / "demos" / "reproduce_section3.py"
    completed = subprocess.run([sys.executable, str(demo), "--quick", "--out", str(tmp_path)],
                               capture_output=True, text=True, timeout=300, check=False)
    assert completed.returncode == 0, completed.stderr
    assert "fitted log-log slope" in completed.stdout
    assert "imperfect_no_feedback" in completed.stdout
    names = {p.name for p in tmp_path.glob("*.png")}
    assert {"fig4_bioreactor_open_loop.png", "fig5_bioreactor_error.png",
            "fig6_bioreactor_controls.png", "fig7_arm_sds_project.png",
            "fig8_arm_computed_torque_project.png", "lambda_sweep.png"} <= names
