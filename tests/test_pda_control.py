"""The learned Φ̂ inside the SDS loops of Section 3 (the claims of issue 4).

One network per plant is trained once for the module (modest sizes: a few seconds each).
Thresholds:

* set points: the issue's 0.5 % for the bioreactor; for the arm the reproduction's claim for
  SDS, final ``max |θ − θd| ≤ 1e-3`` rad after reaching the paper's stop criterion;
* accuracy of Φ̂ on held-out states: measured against the paper's own "imperfect" models,
  computed here on the same held-out data - the bioreactor model with γ̂ = 1.1 γ, and the
  nominal arm model driving the perturbed arm. Those are the model errors the paper shows
  SDS compensating; a learned model that is meant to replace the analytic one must be an
  order of magnitude better (median below a tenth, 90th percentile below a quarter);
* sign-properness: Theorem 2.4 needs ``AᵀÂ`` and ``ÂᵀÂ`` positive definite uniformly over
  the domain, so every held-out state must pass (fraction 1.0), with a margin of at least a
  tenth of the analytic model's own ``λ_min(AᵀA)`` there.
"""

import numpy as np
import pytest

import sim
from pda_net import (
    PDANetwork,
    evaluate_network,
    load_network,
    run_arm_protocol,
    run_bioreactor_protocol,
    save_network,
)
from pda_net._evaluation import (
    HELDOUT_SEED,
    PROJECT_ARM_GAINS,
    relative_errors,
    train_network,
)
from pda_net._exploration import Exploration


@pytest.fixture(scope="module")
def bioreactor_net():
    return train_network("bioreactor", 100, 30000, seed=0)[0]


@pytest.fixture(scope="module")
def arm_net():
    return train_network("arm", 150, 40000, seed=0)[0]


@pytest.fixture(scope="module")
def bioreactor_runs(bioreactor_net):
    return {"sds": run_bioreactor_protocol(bioreactor_net.phi_hat),
            "feedforward": run_bioreactor_protocol(bioreactor_net.phi_hat, feedback=False)}


def _reference_errors(plant, wrong_model, explored_params=None):
    q, qdot, u = Exploration(plant, params=explored_params,
                             random_state=HELDOUT_SEED).sample(2000)
    return relative_errors(lambda a, b: np.array([wrong_model(x, y) for x, y in zip(
        a, b, strict=True)]), q, qdot, u)


# ---------------------------------------------------------------------------------------
# bioreactor


def test_sds_with_learned_phi_reaches_both_bioreactor_set_points(bioreactor_runs):
    run = bioreactor_runs["sds"]
    print("SDS learned Φ̂, final error % per phase:", run.final_error_percent)
    assert run.status == "completed"
    assert np.max(np.abs(run.final_error_percent)) <= 0.5


def test_feedforward_alone_with_the_same_learned_phi_is_worse(bioreactor_runs):
    # Without the integrator nothing removes the error of b̂ at the set point, so
    # feed-forward alone keeps a steady offset that SDS integrates away.
    sds, ff = bioreactor_runs["sds"], bioreactor_runs["feedforward"]
    print("feed-forward learned Φ̂, final error % per phase:", ff.final_error_percent)
    assert ff.status == "completed"
    assert ff.final_error > sds.final_error


def test_learned_bioreactor_phi_is_accurate_and_sign_proper(bioreactor_net):
    result = evaluate_network(bioreactor_net, "bioreactor")
    wrong = sim.BioreactorPhiHat(sim.BioreactorParams().replace(gamma=1.1 * 0.48))
    reference = _reference_errors("bioreactor", wrong)
    print(result.to_json(), "γ̂ = 1.1γ median/p90:", np.median(reference),
          np.percentile(reference, 90))
    assert result.phi_relative_error_median < 0.1 * np.median(reference)
    assert result.phi_relative_error_p90 < 0.25 * np.percentile(reference, 90)
    assert result.sign_proper_fraction == 1.0
    own = np.linalg.eigvalsh(np.einsum("nki,nkj->nij", result.A_true, result.A_true))[:, 0]
    assert result.extra["lambda_min_cross_min"] > 0.1 * own.min()


# ---------------------------------------------------------------------------------------
# arm


def test_project_gains_work_with_the_analytic_model():
    analytic = sim.ArmPhiHat(sim.ArmParams.nominal())
    for arm in ("nominal", "perturbed"):
        run = run_arm_protocol(analytic, arm=arm)
        assert run.reached, (arm, run.final_error)


@pytest.mark.parametrize("arm", ["nominal", "perturbed"])
def test_sds_with_learned_phi_reaches_the_arm_target(arm_net, arm):
    run = run_arm_protocol(arm_net.phi_hat, arm=arm)
    print(f"SDS learned Ψ̂0 on the {arm} arm: reached at {run.time_to_reach} s, final error "
          f"{run.final_error:.2e} rad; gains {PROJECT_ARM_GAINS}")
    assert run.status == "completed"
    assert run.reached
    assert run.final_error <= 1e-3


def test_arm_feedforward_alone_with_the_learned_phi_is_worse(arm_net):
    # On the perturbed arm (masses doubled) the learned nominal model supplies about half
    # of the gravity torque, and without the integrator the arm settles where the
    # acceleration field's stiffness kv λp M̂ makes up the rest: an offset of order
    # ΔG/(kv λp M̂22) ≈ 60 N m / (16 · 7 kg m²) ≈ 0.5 rad.
    sds = run_arm_protocol(arm_net.phi_hat, arm="perturbed")
    ff = run_arm_protocol(arm_net.phi_hat, arm="perturbed", feedback=False)
    print(f"feed-forward learned Ψ̂0 on the perturbed arm: final error {ff.final_error:.3f} "
          f"rad (SDS {sds.final_error:.1e})")
    assert not ff.reached
    assert ff.final_error > 0.1


def test_learned_arm_phi_is_accurate_and_sign_proper(arm_net):
    result = evaluate_network(arm_net, "arm")
    nominal = sim.ArmPhiHat(sim.ArmParams.nominal())
    reference = _reference_errors("arm", nominal, explored_params=sim.ArmParams.perturbed())
    print(result.to_json(), "nominal model on the perturbed arm, median/p90:",
          np.median(reference), np.percentile(reference, 90))
    assert result.phi_relative_error_median < 0.1 * np.median(reference)
    assert result.phi_relative_error_p90 < 0.25 * np.percentile(reference, 90)
    assert result.sign_proper_fraction == 1.0
    own = np.linalg.eigvalsh(np.einsum("nki,nkj->nij", result.A_true, result.A_true))[:, 0]
    assert result.extra["lambda_min_cross_min"] > 0.1 * own.min()


# ---------------------------------------------------------------------------------------
# determinism


def _learned_arrays(network, tmp_path, name):
    path = tmp_path / f"{name}.npz"
    save_network(network, path)
    with np.load(path, allow_pickle=False) as data:
        return {key: data[key] for key in data.files}


def test_same_seed_gives_a_bit_identical_network(tmp_path):
    first = _learned_arrays(train_network("bioreactor", 40, 4000, seed=7)[0], tmp_path, "a")
    second = _learned_arrays(train_network("bioreactor", 40, 4000, seed=7)[0], tmp_path, "b")
    other = _learned_arrays(train_network("bioreactor", 40, 4000, seed=8)[0], tmp_path, "c")
    assert first.keys() == second.keys()
    for key in first:
        np.testing.assert_array_equal(first[key], second[key], err_msg=key)
    assert not np.array_equal(first["pda.bias_weights_"], other["pda.bias_weights_"])


def test_loaded_network_controls_exactly_like_the_trained_one(bioreactor_net, tmp_path):
    path = tmp_path / "bio.npz"
    save_network(bioreactor_net, path)
    loaded = load_network(path)
    a = run_bioreactor_protocol(bioreactor_net.phi_hat)
    b = run_bioreactor_protocol(loaded.phi_hat)
    np.testing.assert_array_equal(a.state, b.state)
    assert isinstance(loaded, PDANetwork)


# ---------------------------------------------------------------------------------------
# on-line learning inside the loop (Corollary 2.5)


def test_online_learning_under_arm_sds_keeps_the_conditions_and_the_task(arm_net):
    # The map of the nominal arm keeps learning while SDS (Theorem 2.4's scheme) drives the
    # perturbed arm to θd and back. Corollary 2.5 asks for AᵀÂ(t) and Â(t)ᵀÂ(t) to stay
    # positive definite on the domain: checked on a tube of states around the path at every
    # 20th tick, together with the task and the fact that the map did change and got closer
    # to the perturbed arm's Ψ0 there.
    from pda_net import ARM_START, ARM_TARGET, OnlinePDAMap

    perturbed = sim.ArmParams.perturbed()
    rng = np.random.default_rng(0)
    lam = rng.random((200, 1))
    states = ARM_START + lam * (ARM_TARGET - ARM_START) + rng.normal(scale=0.03,
                                                                     size=(200, 3))
    online = OnlinePDAMap(
        arm_net.phi_hat, learning_rate=0.2, true_A=lambda q: sim.arm_inertia(q, perturbed),
        phi_true=lambda q, a: sim.arm_simplified_inverse_dynamics(q, a, perturbed),
        domain_states=states, domain_velocities=rng.normal(scale=3.0, size=(200, 3)),
        record_every=20)
    x = np.concatenate([ARM_START, np.zeros(3)])
    for target in (ARM_TARGET, ARM_START):
        run = sim.simulate(sim.Arm(perturbed), sim.ArmSDS(online, target, **PROJECT_ARM_GAINS),
                           x, 5.0, step=0.01, control_period=0.01, sensor="finite_difference")
        x = run.state[-1]
        assert run.status == "completed"
        assert np.abs(x[:3] - target).max() < 1e-3
    h = online.history_
    assert len(h["tick"]) > 900
    assert min(h["domain_cross_min"]) > 0 and min(h["domain_gram_min"]) > 0
    assert not np.array_equal(online.pda.bias_weights_, arm_net.phi_hat.bias_weights_)
    assert h["domain_error_median"][-1] < h["domain_error_median"][0]


def test_network_drives_the_plant_from_an_activity_map(bioreactor_net):
    # Interneurons sense activity differences along their connections; for an activity that
    # is linear in the node positions, a(w) = ⟨g, w⟩, every difference quotient is exactly
    # the component of g along the connection, so the control equals Φ̂(q, κ g).
    g = np.array([0.02, -0.05])
    activity = bioreactor_net.nodes_ @ g
    q = np.array([0.15, 0.83])
    np.testing.assert_allclose(bioreactor_net.drive(q, activity, speed_gain=2.0),
                               bioreactor_net.phi_hat(q, 2.0 * g), rtol=1e-10, atol=1e-12)
    with pytest.raises(ValueError, match="activity"):
        bioreactor_net.drive(q, activity[:-1])


def test_learned_b_hat_has_the_right_slope_at_the_set_points(bioreactor_net):
    # Near a set point the closed loop sees ∂b̂/∂c − ∂b/∂c as an uncompensated part of the
    # open-loop Jacobian, multiplied by B (‖B‖ ≈ 0.9). With ‖∂b/∂c‖ ≈ 7.5 there, a 10 %
    # slope error leaves ≈ 0.7 1/s, inside the 1.3 1/s (λ + Λ) the SDS loop has to spare;
    # the second set point is open-loop unstable, so this is what holds the plant there.
    from pda_net import BIOREACTOR_SET_POINTS

    true = sim.BioreactorPhiHat()
    h = 1e-4  # central differences: O(h²) error, far below the tolerance
    for c in BIOREACTOR_SET_POINTS[1:]:
        def slope(f, c=c):
            return np.column_stack([(f(c + h * e) - f(c - h * e)) / (2 * h) for e in np.eye(2)])
        learned, exact = slope(bioreactor_net.phi_hat.b_hat), slope(true.b_hat)
        assert np.linalg.norm(learned - exact) < 0.1 * np.linalg.norm(exact), (c, learned)
