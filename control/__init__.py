"""Control laws, plants and the closed loop, for any robot.

Any control law (``ControlLaw``; the paper's CTC, PCWO and PC among them) on the task-space model or MuJoCo.

>>> from rprs.control import simulate, Circle, Disturbances
>>> simulate(Circle(), "pc", disturbances=Disturbances.off()).kappa_rms_mm
"""

from rprs.dynamics.paths import Circle, Polygon, Sampled
from rprs.dynamics.trajectory import path_named as path

from .batch import RunList, RunOutcome, RunSpec, run_batch, run_one
from .disturbances import Disturbances
from .export import export_controller
from .exported import load_law
from .harness import PLANTS, simulate
from .laws import CONTROLLERS, CTC, LAWS, PC, PCWO, TS, ControlLaw, Gains, Terms
from .plants import PLANT_TYPES, Plant
from .results import GuardStop, SimulationResult
from .stop import RHO_LIMIT

__all__ = [
    "CONTROLLERS",
    "CTC",
    "ControlLaw",
    "LAWS",
    "PC",
    "PCWO",
    "Terms",
    "Circle",
    "Disturbances",
    "Gains",
    "GuardStop",
    "PLANTS",
    "PLANT_TYPES",
    "Plant",
    "RHO_LIMIT",
    "Polygon",
    "RunList",
    "RunOutcome",
    "RunSpec",
    "Sampled",
    "SimulationResult",
    "TS",
    "export_controller",
    "load_law",
    "path",
    "run_batch",
    "run_one",
    "simulate",
]
