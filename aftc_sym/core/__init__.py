"""Foundation: the error root, argument validation, atomic file writing and the named-block state layout; imports nothing else of aftc_sym."""
