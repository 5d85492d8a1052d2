"""Integration: the Dormand-Prince step with dense output and root location, the compiled
kernels that integrate each model's equations, and the trajectory memo."""
