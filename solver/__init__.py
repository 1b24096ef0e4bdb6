"""hypodyn solver: LTCA data, mesh synthesis, the 14-DOF hypoid model and its analyses.

A pure numerical library: no file, network or database access. SI units throughout.
"""
