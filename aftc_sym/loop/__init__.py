"""The closed loop of a plant under a controller object, its state layout, the discrete controller step and python-control systems; may import core, plants and controllers."""
