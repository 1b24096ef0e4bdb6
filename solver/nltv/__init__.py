"""Nonlinear time-varying (NLTV) dynamics of the 14-DOF hypoid model (physics.md §3.3–§5)."""
