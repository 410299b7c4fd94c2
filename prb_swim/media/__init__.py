"""Layer 4, media: plots, offscreen rendering, marker tracking."""
