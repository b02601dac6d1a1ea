"""Layer 2: plants (Eqs. 14 / 43: F, G, disturbance, parameters, bounds) and references R(t); may import core."""
