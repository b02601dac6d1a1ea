"""Controllers: the interface, the signed power, the sliding surface (Eq. 16), the AFTC law (Eqs. 29-31), the baselines and their registry by name; may import core and plants."""
