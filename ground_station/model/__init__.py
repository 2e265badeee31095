"""The ensemble model of MODEL.md: rates, gains, moments, exact master equation."""
