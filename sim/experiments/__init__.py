"""The experiments of Section 3 of the paper, as functions that return result objects.

* :mod:`._bioreactor`: Section 3.1 (Figs. 4-6) — :func:`run_bioreactor_experiment`.
* :mod:`._arm`: Section 3.2 (Figs. 7-8) — :func:`run_arm_experiment`.
* :mod:`._lambda_sweep`: the O(1/Λ) bound of the tracking error — :func:`run_lambda_sweep`.
* :mod:`._figures`: the figures (matplotlib imported lazily, Agg when no backend is set).

``pda-net reproduce`` and ``demos/reproduce_section3.py`` call exactly these functions.
"""

from sim.experiments._arm import (
    ARM_HORIZON,
    ARM_START,
    ARM_TARGET,
    ARM_TOLERANCE,
    CONTROL_PERIODS,
    GAINS,
    ArmExperiment,
    ArmRun,
    arm_controller,
    run_arm_case,
    run_arm_experiment,
    sds_linearisation,
)
from sim.experiments._bioreactor import (
    BIOREACTOR_CASES,
    BioreactorCaseRun,
    BioreactorExperiment,
    BioreactorProtocol,
    HopfScan,
    OpenLoopRun,
    bioreactor_open_loop,
    hopf_control,
    hopf_scan,
    open_loop_eigenvalues,
    run_bioreactor_case,
    run_bioreactor_experiment,
)
from sim.experiments._figures import (
    plot_arm_runs,
    plot_bioreactor_controls,
    plot_bioreactor_errors,
    plot_bioreactor_open_loop,
    plot_lambda_sweep,
    plot_overview,
    save_figures,
)
from sim.experiments._lambda_sweep import (
    LambdaSweep,
    LambdaSweepSettings,
    OrbitSpeedField,
    run_lambda_sweep,
    tracking_error_for_gain,
)

__all__ = [
    "ARM_HORIZON",
    "ARM_START",
    "ARM_TARGET",
    "ARM_TOLERANCE",
    "BIOREACTOR_CASES",
    "CONTROL_PERIODS",
    "GAINS",
    "ArmExperiment",
    "ArmRun",
    "BioreactorCaseRun",
    "BioreactorExperiment",
    "BioreactorProtocol",
    "HopfScan",
    "LambdaSweep",
    "LambdaSweepSettings",
    "OpenLoopRun",
    "OrbitSpeedField",
    "arm_controller",
    "bioreactor_open_loop",
    "hopf_control",
    "hopf_scan",
    "open_loop_eigenvalues",
    "plot_arm_runs",
    "plot_bioreactor_controls",
    "plot_bioreactor_errors",
    "plot_bioreactor_open_loop",
    "plot_lambda_sweep",
    "plot_overview",
    "run_arm_case",
    "run_arm_experiment",
    "run_bioreactor_case",
    "run_bioreactor_experiment",
    "run_lambda_sweep",
    "save_figures",
    "sds_linearisation",
    "tracking_error_for_gain",
]
