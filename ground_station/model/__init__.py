"""The ensemble model of docs/model.md: rates, gains, moments, exact master equation."""
