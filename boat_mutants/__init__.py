"""Mutation testing of the boat code (onboard/ and firmware/): python -m boat_mutants."""
