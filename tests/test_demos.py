"""The demos run in their short mode, write their pictures, and show what they claim.

(``reproduce_section3.py`` and ``pda_obstacle_avoidance.py`` have their own tests in
``test_reproduction.py`` and ``test_pda_planning.py``.)
"""

import json
import subprocess
import sys
from pathlib import Path

import pytest

DEMOS = Path(__file__).resolve().parents[1] / "demos"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
GIF_MAGIC = (b"GIF87a", b"GIF89a")


def _run_demo(name, out, *extra):
    completed = subprocess.run(
        [sys.executable, str(DEMOS / name), "--quick", "--out", str(out), *extra],
        capture_output=True, text=True, timeout=300,
    )
    assert completed.returncode == 0, completed.stderr[-2000:]
    return completed.stdout


def _assert_pictures(out, names):
    for name in names:
        data = (out / name).read_bytes()
        magic_ok = data.startswith(PNG_MAGIC) if name.endswith(".png") else \
            data.startswith(GIF_MAGIC)
        # a picture with axes, lines and text is tens of kB; a blank canvas is a few kB
        assert magic_ok and len(data) > 10_000, name


def test_plan_maze_demo(tmp_path):
    stdout = _run_demo("plan_maze.py", tmp_path)
    _assert_pictures(tmp_path, ["plan_maze.png", "plan_blocks.png", "plan_boundaries.png",
                                "plan_speed_profile.png", "plan_inflow.png"])
    # the Neumann maps of the maze and of the obstacle field are certified and descended
    assert stdout.count("certificate: ok (descent reaches the goal") == 2
    assert stdout.count("descent reached") == 2
    # the maze's dead ends: plateaus with the inflow at the plant, none with it everywhere,
    # where the descent from every free cell reaches the goal
    plant = next(line for line in stdout.splitlines() if "[maze, inflow at the plant]" in line)
    free = next(line for line in stdout.splitlines() if "[maze, inflow everywhere]" in line)
    assert "certificate ok" in plant and "reaches the goal: False" in plant
    assert " 0 plateau cells" not in plant
    assert "certificate ok: 0 plateau cells" in free and "reaches the goal: True" in free


def test_replanning_animation_demo(tmp_path):
    _run_demo("replanning_animation.py", tmp_path)
    _assert_pictures(tmp_path, ["replanning.gif", "replanning_residual.png"])


def test_learned_vs_analytic_demo(tmp_path):
    report = tmp_path / "numbers.json"
    _run_demo("pda_learned_vs_analytic.py", tmp_path, "--json", str(report))
    _assert_pictures(tmp_path, ["bioreactor_A_hat.png", "bioreactor_runs.png",
                                "arm_A_hat.png", "arm_runs_perturbed.png"])
    numbers = json.loads(report.read_text())
    bio, arm = numbers["bioreactor_runs"], numbers["arm_runs"]
    # the claims of issue 4: SDS with the learned Φ̂ within 0.5 % of both set points, and
    # at θd on the nominal and the perturbed arm
    assert bio["SDS / learned"]["final_error"] < 0.5
    for arm_kind in ("nominal", "perturbed"):
        assert arm[f"SDS / learned / {arm_kind}"]["reached"]
    # feed-forward alone cannot compensate the doubled masses: it never reaches θd
    assert not arm["feed-forward / learned / perturbed"]["reached"]


def test_online_training_demo(tmp_path):
    report = tmp_path / "numbers.json"
    _run_demo("pda_online_training.py", tmp_path, "--json", str(report))
    _assert_pictures(tmp_path, ["arm_online.png", "bioreactor_online.png"])
    numbers = json.loads(report.read_text())
    # Corollary 2.5: while Φ̂ learns on-line the sign-properness margins stay positive and
    # no run diverges
    for run in numbers["arm"]["on-line"]:
        assert run["status"] == "completed"
        assert run["min_cross"] > 0 and run["min_gram"] > 0


def test_arm_cspace_replanning_demo(tmp_path):
    report = tmp_path / "numbers.json"
    _run_demo("arm_cspace_replanning.py", tmp_path, "--json", str(report))
    _assert_pictures(tmp_path, ["arm_cspace_angles.png", "arm_cspace_workspace.png"])
    runs = json.loads(report.read_text())["runs"]
    assert all(r["status"] == "completed" for r in runs.values())  # nothing diverged
    # the field of t = 0 leads into the ball that comes down behind the base; the field
    # re-planned as it moves leads round it to the goal, keeping the links clear of it
    assert runs["planned once"]["min_clearance"] < 0
    assert runs["re-planned"]["time_to_reach"] is not None
    assert runs["re-planned"]["min_clearance"] > 0
    assert runs["re-planned"]["plans"] >= 12 / 0.2  # every 0.2 s of the 12 s horizon
    # the plant-centred map (inflow at the arm) does not lead there; with the inflow spread
    # over all free cells the map has no plant image and leads to the goal
    assert runs["re-planned, inflow at the arm"]["time_to_reach"] is None
    everywhere = runs["re-planned, inflow everywhere"]
    assert everywhere["time_to_reach"] is not None and everywhere["min_clearance"] > 0


@pytest.mark.parametrize("demo", sorted(p.name for p in DEMOS.glob("*.py")))
def test_every_demo_has_a_title_sections_and_a_quick_mode(demo):
    text = (DEMOS / demo).read_text()
    assert text.lstrip().startswith(('"""', "#!")), "title docstring"
    assert "# %%" in text and "--quick" in text
