"""The optimal hovering configuration NLP (thesis sec. 3.3): problem, solvers, verification."""

from .problem import HoverProblem
from .solution import Solution
from .solvers import SOLVERS
from .verify import TOLERANCE, VerificationReport, verify, verify_configuration

__all__ = ["HoverProblem", "Solution", "SOLVERS", "TOLERANCE", "VerificationReport", "verify", "verify_configuration"]
