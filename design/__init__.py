"""Workspaces, tasks and the sizing of any robot's design (the paper's Sect. 4.1, and beyond).

Certification (``workspace``, ``task``), the problem (``problem``), the optimisers
(``ga``: GA, DE and NSGA-II behind one ``minimize``), the sizing for a task (``search``,
``orientation``; all of them in ``sizing``), Pareto fronts (``pareto``) and the efforts as
objectives (``objectives``), written once for every robot of ``rprs.dynamics.robots``.

>>> from rprs.design import optimize, check_box, PathTask
"""

from .search import DesignResult
from .sizing import SizingProblem, SizingResult, max_orientation_scale, optimize
from .task import BoxTask, PathTask, PoseTask, UnionTask
from .workspace import Report, Worst, check_box, scan_box

__all__ = [
    "BoxTask",
    "DesignResult",
    "PathTask",
    "PoseTask",
    "Report",
    "SizingProblem",
    "SizingResult",
    "UnionTask",
    "Worst",
    "check_box",
    "max_orientation_scale",
    "optimize",
    "scan_box",
]
