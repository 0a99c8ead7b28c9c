"""The one place CasADi is imported from, so its thread setting is made before it loads.

IPOPT's linear solver (MUMPS, through OpenMP) would spin a second thread on these
problems of a few dozen variables: twice the CPU for no gain in wall time, and it
starves the other worker when solves run on both cores. Set OMP_NUM_THREADS yourself
to override.
"""

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import casadi as ca  # noqa: E402  (after the environment is set)

__all__ = ["ca"]
