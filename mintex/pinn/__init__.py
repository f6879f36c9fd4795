"""PINN solvers (the method of the seed paper)."""
