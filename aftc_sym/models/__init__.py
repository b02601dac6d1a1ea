"""Layer 6: models by name (hps, pendulum, arm2) or PATH.py:FUNCTION and their spec; may import layers 1-5."""
