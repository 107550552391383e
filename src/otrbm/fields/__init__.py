"""Laplace–Dirichlet fields: P1 assembly, solvers, gradients."""

from .gradients import GradientOperator, nodal_gradient, tet_gradient
from .laplace import LaplaceOperator, LaplaceSolution, barycentric_gradients, solve_laplace, stiffness
from .solvers import BACKENDS, SolveInfo, make_solver

__all__ = [
    "GradientOperator",
    "nodal_gradient",
    "tet_gradient",
    "LaplaceOperator",
    "LaplaceSolution",
    "barycentric_gradients",
    "solve_laplace",
    "stiffness",
    "BACKENDS",
    "SolveInfo",
    "make_solver",
]
