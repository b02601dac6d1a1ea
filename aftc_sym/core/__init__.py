"""Layer 1, the foundation: errors, validation, atomic files, the state layout, schemas, titles; imports no layer."""
