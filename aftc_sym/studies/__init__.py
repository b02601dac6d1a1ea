"""Studies and figures on top of the library: the paper's reproduction, the manipulator's scenarios, the comparison, the Lyapunov study and the plots; may import every layer, never codegen."""
