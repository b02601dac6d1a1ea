"""Layer 5: RK4, CVODES, the open and the sampled-data loop, trajectories, metrics, step counts and memory checks;
may import layers 1-4."""
