"""Flotilla ground station: missions, the ensemble model, the controller daemon."""

__version__ = "0.1.0"
