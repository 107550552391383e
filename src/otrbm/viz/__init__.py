"""Pictures: off-screen renders of fibres and fields (pyvista/VTK)."""

from .render import render_fibers, render_scalar

__all__ = ["render_fibers", "render_scalar"]
