"""Test oracles: slow, obviously-correct numpy twins of the Dr.Jit stages (tests and bench/ only)."""
