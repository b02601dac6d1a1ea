"""Simulation: RK4 / CVODES and the sampled-data loop, trajectories and their metrics; may import core, plants, controllers and loop."""
