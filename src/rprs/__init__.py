"""rprs: design, model and control the 6-DOF spatial 3-RPRS parallel manipulator.

The toolkit's packages are ``rprs.dynamics`` (parameters, kinematics, the CasADi
model), ``rprs.design`` (workspaces, tasks, sizing), ``rprs.control`` (paths,
controllers, the closed loop, MuJoCo) and the command line ``rprs.cli``. Importing
this package imports none of them.
"""

from __future__ import annotations


def __getattr__(name: str):
    # Read on first use: importlib.metadata takes tens of ms, and the command line installs its
    # interrupt handlers only after ``import rprs`` (a SIGTERM before them exits 143, not 130).
    if name == "__version__":
        from rprs.util import version

        globals()[name] = v = version()
        return v
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["__version__"]
