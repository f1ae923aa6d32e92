"""Blocks of the closed loop as python-control nonlinear I/O systems."""
