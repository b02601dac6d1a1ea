"""Layer 7: reproduction, manipulator scenarios, comparison, Lyapunov study, figures; any layer, never codegen."""
