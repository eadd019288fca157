"""The experiments of Section 3 of the paper, as functions that return result objects.

* :mod:`._bioreactor`: Section 3.1 (Figs. 4-6) — :func:`run_bioreactor_experiment`.
* :mod:`._arm`: Section 3.2 (Figs. 7-8) — :func:`run_arm_experiment`.
* :mod:`._lambda_sweep`: the O(1/Λ) bound of the tracking error — :func:`run_lambda_sweep`.
* :mod:`._figures`: the figures (matplotlib imported lazily, Agg when no backend is set).

``pda-net reproduce`` and ``demos/reproduce_section3.py`` call exactly these functions.
"""

from sim.experiments._bioreactor import (
    BIOREACTOR_CASES,
    BioreactorCaseRun,
    BioreactorExperiment,
    BioreactorProtocol,
    OpenLoopRun,
    bioreactor_open_loop,
    hopf_control,
    open_loop_eigenvalues,
    run_bioreactor_case,
    run_bioreactor_experiment,
)

__all__ = [
    "BIOREACTOR_CASES",
    "BioreactorCaseRun",
    "BioreactorExperiment",
    "BioreactorProtocol",
    "OpenLoopRun",
    "bioreactor_open_loop",
    "hopf_control",
    "open_loop_eigenvalues",
    "run_bioreactor_case",
    "run_bioreactor_experiment",
]
