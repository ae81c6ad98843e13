"""The stop rule of a joint-actuated plant, written once for numpy (the harness) and CasADi (the controller).

A plant driven through its joints (MuJoCo's closed chain) cannot pass the forward
singularity: there no joint effort holds the platform. A run on such a plant stops at the
first sample where

- s(mu) has changed sign since the run's first sample (s * s0 < 0): the singularity was crossed;
- or a joint effort rho_j is beyond ``rho_limit`` or not finite: the singularity is near.

rho is the law's joint command J(mu_m)^-T tau_c at the measured pose (``results.RHO_DOC``), s
the singularity measure at the true pose. The same functions, over a namespace of
operations, give the harness's numpy check (``NUMPY_RULE``, samples first) and the flag that the
generated MuJoCo controller computes (``casadi_rule()``, one sample), so that the C loop only
reads that flag and the Python loop, the C loop and the harness's guard stop at the same sample.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

RHO_LIMIT = 1e5  # N m or N: a joint effort beyond this means the forward singularity is near

NUMPY_RULE = SimpleNamespace(
    lt=np.less,
    le=np.less_equal,
    logic_not=np.logical_not,
    logic_or=np.logical_or,
    fabs=np.abs,
    any_joint=lambda flags: np.any(flags, axis=-1),
)


def casadi_rule() -> SimpleNamespace:
    """The rule's operations on CasADi symbols (one sample: s and s0 scalars, rho a column of 6)."""
    import casadi as ca

    return SimpleNamespace(
        lt=ca.lt,
        le=ca.le,
        logic_not=ca.logic_not,
        logic_or=ca.logic_or,
        fabs=ca.fabs,
        any_joint=ca.mmax,  # of 0/1 flags: 1 when any is set
    )


def crossed(s, s0, o=NUMPY_RULE):
    """1 where s has the other sign than s0 (the forward singularity was crossed); s0 = 0: never."""
    return o.lt(s * s0, 0)


def beyond(rho, rho_limit, o=NUMPY_RULE):
    """Per joint, 1 where |rho_j| is beyond ``rho_limit`` (N m or N) or not finite (NaN is beyond)."""
    return o.logic_not(o.le(o.fabs(rho), rho_limit))


def stops(s, s0, rho, rho_limit, o=NUMPY_RULE):
    """The stop rule: s crossed zero since s0, or any joint effort beyond ``rho_limit`` (see the module docstring).

    Parameters
    ----------
    s : the singularity measure of the sample(s), (n,) for numpy or a CasADi scalar
    s0 : s at the run's first sample; 0 before it is known (the first sample cannot have crossed)
    rho : joint efforts, (n, 6) for numpy or a CasADi column of 6, N m or N by the joint's kind
    rho_limit : N m or N
    o : ``NUMPY_RULE`` or ``casadi_rule()``
    """
    return o.logic_or(crossed(s, s0, o), o.any_joint(beyond(rho, rho_limit, o)))


__all__ = ["RHO_LIMIT", "NUMPY_RULE", "casadi_rule", "crossed", "beyond", "stops"]
