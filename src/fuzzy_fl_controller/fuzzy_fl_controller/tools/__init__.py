"""Command-line tools composing the numerical core (offline simulation, comparisons)."""
