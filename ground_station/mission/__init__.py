"""Mission files: loading, validation with file:line errors, the Mission type."""
