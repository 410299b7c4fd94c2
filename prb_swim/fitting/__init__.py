"""Layer 2, fitting: the generic least-squares fitter, measurement readers and system-free identification problems."""
