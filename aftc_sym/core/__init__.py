"""Layer 1, the foundation: errors, validation, atomic files, the state layout, schema versions; imports no layer."""
