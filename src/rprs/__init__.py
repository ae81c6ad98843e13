"""rprs: design, model and control parallel robots (the 6-DOF spatial 3-RPRS, the 6-UPS Gough–Stewart platform).

The verbs a script needs are here, for any robot (its design says which)::

    import rprs

    d = rprs.load_design("paper-W3").geometry
    rprs.ik(mu, d).q                       # joint coordinates of a pose
    rprs.fk(q, d).mu                       # the pose of joint coordinates
    rprs.reach(mu, d).reachable            # every limit at a pose, with what is violated
    rprs.effort(rprs.path("circle"), d)    # joint efforts along a timed path
    rprs.optimize("W1")                    # size a design for a workspace or a task
    rprs.pareto(...)                       # a certified Pareto front of sizes and efforts
    rprs.retime(path, d, limits)           # the fastest timing the motors allow
    rprs.simulate(path, "pc", d)           # a closed loop (a ControlLaw of your own, too)
    rprs.export_controller(out, law, d)    # the law as dependency-free C
    rprs.save_design("d.json", result)

Each is re-exported from the subpackages, which hold everything else: ``rprs.dynamics``
(robots, parameters, kinematics, the CasADi model), ``rprs.design`` (workspaces, tasks, sizing),
``rprs.control`` (control laws, plants, the closed loop, MuJoCo, C export) and the command line
``rprs.cli``. Importing this package imports none of them: each verb is imported on first use.
"""

from __future__ import annotations

# name -> (module, attribute): the flat namespace, read on first use.
VERBS = {
    "ik": ("rprs.dynamics.robot", "ik"),
    "fk": ("rprs.dynamics.robot", "fk"),
    "reach": ("rprs.dynamics.robot", "reach"),
    "effort": ("rprs.dynamics.effort", "path_efforts"),
    "path": ("rprs.dynamics.trajectory", "path_named"),
    "load_design": ("rprs.dynamics.designfile", "load_design"),
    "save_design": ("rprs.dynamics.designfile", "save_design"),
    "optimize": ("rprs.design.sizing", "optimize"),
    "pareto": ("rprs.design.pareto", "pareto"),
    "retime": ("rprs.design.retime", "retime"),
    "simulate": ("rprs.control.harness", "simulate"),
    "ControlLaw": ("rprs.control.laws", "ControlLaw"),
    "export_controller": ("rprs.control.export", "export_controller"),
}


def __getattr__(name: str):
    # Read on first use: importlib.metadata takes tens of ms, and the command line installs its
    # interrupt handlers only after ``import rprs`` (a SIGTERM before them exits 143, not 130).
    if name == "__version__":
        from rprs.util import version

        globals()[name] = v = version()
        return v
    if name in VERBS:
        import importlib

        module, attr = VERBS[name]
        globals()[name] = value = getattr(importlib.import_module(module), attr)
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted([*globals(), *VERBS, "__version__"])


__all__ = ["__version__", *VERBS]
