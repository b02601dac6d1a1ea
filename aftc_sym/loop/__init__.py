"""Layer 4: the closed loop of a plant under a controller object, the discrete step, python-control; may import 1-3."""
