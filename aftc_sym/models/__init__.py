"""Models by name: the built-in models (hps, pendulum, arm2), a user's PATH.py:FUNCTION and the picklable spec; may import every library layer below (core to simulation)."""
