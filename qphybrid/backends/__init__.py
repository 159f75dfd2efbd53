"""The QP backends of :mod:`qphybrid.solvers`, one module per family (get them by name there).

:mod:`~qphybrid.backends.base` holds the :class:`QPSolver` base class and the
helpers the backends share; :mod:`~qphybrid.backends.daqp`,
:mod:`~qphybrid.backends.proxqp`, :mod:`~qphybrid.backends.osqp`,
:mod:`~qphybrid.backends.piqp` the persistent backends;
:mod:`~qphybrid.backends.qpsolvers_generic` any other qpsolvers backend; and
:mod:`~qphybrid.backends.casadi` the CasADi ``conic`` plugins; and
:mod:`~qphybrid.backends.fallback` a solver with a second one behind it.
"""

from __future__ import annotations

from qphybrid.backends.base import QPSolver, silenced
from qphybrid.backends.casadi import CASADI_CANDIDATES, CASADI_PREFIX, CasadiSolver
from qphybrid.backends.daqp import DaqpSolver
from qphybrid.backends.fallback import FallbackSolver
from qphybrid.backends.osqp import OsqpSolver
from qphybrid.backends.piqp import PiqpSolver
from qphybrid.backends.proxqp import ProxqpSolver
from qphybrid.backends.qpsolvers_generic import QpsolversSolver

__all__ = [
    "CASADI_CANDIDATES",
    "CASADI_PREFIX",
    "CasadiSolver",
    "DaqpSolver",
    "FallbackSolver",
    "OsqpSolver",
    "PiqpSolver",
    "ProxqpSolver",
    "QPSolver",
    "QpsolversSolver",
    "silenced",
]
