"""Plants (Eq. 14 / 43: F, G, disturbance, parameters and their bounds) and references R(t) to track; may import core."""
