"""Layer 1, the foundation: errors, validation, files, the state layout, schemas, titles, settle tolerance."""
