"""`flotilla reproduce`: the paper's figures next to exact and simulated values."""
