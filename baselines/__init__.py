"""The classical solvers and pinn-shooting, installed as mintex.baselines (modules starting with _ are helpers)."""
