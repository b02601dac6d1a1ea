"""Foundation: the error root, argument validation, atomic file writing, the named-block state layout, the result files' schema versions and the version; imports nothing else of aftc_sym."""
