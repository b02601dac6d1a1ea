"""Layer 1, the foundation: errors, validation, files, the state layout, schemas, settle tolerance; imports no layer."""
