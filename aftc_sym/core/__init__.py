"""Layer 1, the foundation: errors, validation, files, the state layout, schemas, titles, settle tolerance, the
registries' names (``_catalog``: what a command line lists without CasADi)."""
