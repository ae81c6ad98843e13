"""What optimize and its Pareto front print and pass alike: designs as text, progress, the task described."""

from __future__ import annotations

from . import _common as c


def variables_text(rob, x, digits: int = 5) -> str:
    """The design variables with their values, as "r = 0.15237 m, l = ..."."""
    return ", ".join(f"{v.name} = {float(xi):.{digits}f} {v.unit}".rstrip() for v, xi in zip(rob.variables, x))


def size_text(rob) -> str:
    """The objective's terms, as "r + l + d_max"."""
    return " + ".join(v.name for v in rob.variables)


def progress_of(args):
    terms = size_text(c.robot(args))

    def fmt(h):
        share = "" if h.get("feasible_share") is None else f", feasible {100 * h['feasible_share']:3.0f} %"
        return (
            f"  generation {h['generation']:4d}: best {terms} = {h['best_objective']:.5f} m, "
            f"violation {h['best_violation']:.3g}{share}"
        )

    return c.progress_printer(args, fmt)


def is_circle(task) -> bool:
    return getattr(getattr(task, "path", None), "name", None) == "circle"


def circle_at(task, dz: float):
    """The circle task at orientation scale k, as ``task`` otherwise (its omega, duration, z shift)."""
    from rprs.design.task import PathTask
    from rprs.dynamics.paths import Circle, shifted

    p = task.path

    def make(k):
        return PathTask(shifted(Circle(p.omega, k, p.duration), dz), task.sample_period)

    return make


def robot_kw(rob) -> dict:
    """robot= for the design layer's entry points, which cannot tell the robot from a task."""
    return {"robot": rob.name}


def describe(args, task) -> dict:
    from rprs.design.task import PoseTask

    if isinstance(task, PoseTask):
        return {"kind": "poses", "file": args.poses, "poses": len(task.poses)}
    return task.describe()
