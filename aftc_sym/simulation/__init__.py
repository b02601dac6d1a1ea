"""Layer 5: RK4, CVODES, the open and the sampled-data loop, trajectories, metrics; may import layers 1-4."""
