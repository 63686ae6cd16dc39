"""Learned warm starts for the hovering NLP (numpy inference, shipped pretrained)."""

from .nearest import NearestNeighbourStart
from .warm_start import PolicyLoadError, WarmStart

__all__ = ["NearestNeighbourStart", "PolicyLoadError", "WarmStart"]
