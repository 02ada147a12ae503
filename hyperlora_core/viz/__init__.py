"""Pictures of motion for people: stick-figure strips (PNG) and animations (GIF)."""
from .render import render_gif, render_strip

__all__ = ["render_gif", "render_strip"]
