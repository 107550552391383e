"""Labelled tetrahedral meshes: the type, tags, checks, topology and generated shapes."""

from .core import Mesh, signed_volumes
from .tags import CANONICAL_TAGS, FIBER_TAGS, parse_label_map

__all__ = ["Mesh", "signed_volumes", "CANONICAL_TAGS", "FIBER_TAGS", "parse_label_map"]
