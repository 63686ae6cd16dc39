"""Learned warm starts for the hovering NLP (numpy inference, shipped pretrained).

Importing this package registers the named starts ``"policy"`` (:class:`WarmStart`) and
``"nearest"`` (:class:`NearestNeighbourStart`) with :func:`uvms_gym.optim.starts.register_start`,
so ``HoverProblem.solve(start="policy")`` works without the optim layer importing this one.
"""

from ..optim.starts import register_start
from .card import PolicyLoadError
from .nearest import NearestNeighbourStart
from .warm_start import WarmStart

__all__ = ["NearestNeighbourStart", "PolicyLoadError", "WarmStart"]

# The shipped policy (or memory) trained for the problem's own spec; another spec's is refused,
# and a spec with none says how to train one (PolicyLoadError).
register_start("policy", lambda problem: WarmStart.load("default", spec=problem.spec))
register_start("nearest", lambda problem: NearestNeighbourStart.load("default", spec=problem.spec))
