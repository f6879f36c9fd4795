"""mintex: a benchmark harness for minimum threat exposure trajectory optimization (PINN vs. classical)."""
