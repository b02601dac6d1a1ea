"""Layer 3: signed power, surface (Eq. 16), AFTC law (Eqs. 29-31), baselines, their registry; may import 1-2."""
