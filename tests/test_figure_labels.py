"""Every panel of the network's figures names the coordinates it draws.

``pda-net evaluate --out`` draws the learned bioreactor network through
:func:`pda_net._plotting_geometry.plot_planning` (the arm's 3-D one through
:func:`~pda_net._plotting_geometry.plot_geometry`), and ``demos/pda_obstacle_avoidance.py``
its planning panels; before, none of their axes said what x and y were.
"""

import runpy
import sys
from pathlib import Path

import numpy as np
import pytest

from pda_net._exploration import BIOREACTOR_SET_POINTS, default_region
from pda_net._geometry import GeometryLayer
from pda_net._lateral import LateralConnections
from pda_net._planning import NetworkPlanner
from pda_net._plotting_geometry import (
    STATE_AXIS_LABELS,
    _pyplot,
    plot_geometry,
    plot_planning,
)

DEMO = Path(__file__).resolve().parents[1] / "demos" / "pda_obstacle_avoidance.py"


def _labels(fig):
    """(xlabel, ylabel[, zlabel]) of every axes of ``fig`` but the colour bars."""
    return [(ax.get_xlabel(), ax.get_ylabel()) + ((ax.get_zlabel(),) if ax.name == "3d" else ())
            for ax in fig.axes if ax.get_label() != "<colorbar>"]


def _learn(region, n_nodes, seed):
    rng = np.random.default_rng(seed)
    layer = GeometryLayer(n_nodes, random_state=seed)
    lateral = LateralConnections()
    layer.fit(region.scale(rng.random((60 * n_nodes, region.dim))), lateral=lateral)
    return layer, lateral


@pytest.fixture(scope="module")
def bioreactor_planner():
    """40 nodes over the bioreactor's operating region, planning between two set points
    (what ``pda-net evaluate`` draws)."""
    planner = NetworkPlanner(*_learn(default_region("bioreactor"), 40, seed=0))
    planner.set_plant(BIOREACTOR_SET_POINTS[0]).set_goal(BIOREACTOR_SET_POINTS[-1])
    planner.replan()
    return planner


@pytest.fixture
def figures():
    """Figures a test makes, closed afterwards."""
    made = []
    yield made
    for fig in made:
        _pyplot().close(fig)


def test_planning_panels_name_the_bioreactor_state(bioreactor_planner, figures):
    figures.append(plot_planning(bioreactor_planner, bioreactor_planner.follow(),
                                 axis_labels="bioreactor"))
    assert _labels(figures[0]) == [("c1 (cell mass)", "c2 (substrate)")] * 4


def test_planning_panels_are_labelled_by_default(bioreactor_planner, figures):
    figures.append(plot_planning(bioreactor_planner, bioreactor_planner.follow()))
    assert _labels(figures[0]) == [("q1", "q2")] * 4


def test_3d_geometry_names_all_three_coordinates(figures):
    layer, lateral = _learn(default_region("arm"), 30, seed=1)
    figures.append(_pyplot().figure())
    ax = plot_geometry(layer, lateral, ax=figures[0].add_subplot(projection="3d"),
                       axis_labels="arm")
    assert _labels(ax.figure) == [STATE_AXIS_LABELS["arm"]]


def test_a_callers_own_labels_are_kept(bioreactor_planner, figures):
    figures.append(_pyplot().figure())
    ax = figures[0].add_subplot()
    ax.set_xlabel("mine")
    plot_geometry(bioreactor_planner.layer, bioreactor_planner.graph, ax=ax)
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("mine", "q2")


@pytest.mark.parametrize("axis_labels, message", [
    ("pendulum", "one of ['arm', 'bioreactor']"),
    (("c1",), "must name the 2 plotted coordinates"),
    (("c1", 2), "must name the 2 plotted coordinates"),
], ids=["unknown-plant", "too-few", "not-a-name"])
def test_bad_axis_labels_are_refused_before_drawing(bioreactor_planner, figures,
                                                    axis_labels, message):
    figures.append(_pyplot().figure())
    ax = figures[0].add_subplot()
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        plot_geometry(bioreactor_planner.layer, bioreactor_planner.graph, ax=ax,
                      axis_labels=axis_labels)
    assert not ax.collections


def test_obstacle_avoidance_demo_labels_every_panel(tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    saved = {}
    monkeypatch.setattr(Figure, "savefig",
                        lambda fig, path, **kwargs: saved.setdefault(Path(path).name,
                                                                     _labels(fig)))
    monkeypatch.setattr(sys, "argv", [str(DEMO), "--quick", "--out", str(tmp_path)])
    runpy.run_path(str(DEMO), run_name="__main__")
    position = ("x1 (position, unit square)", "x2 (position, unit square)")
    assert saved == {"pda_geometry.png": [position],
                     "pda_planning_walls.png": [position] * 4,
                     "pda_planning_walls_moved.png": [position] * 4}
