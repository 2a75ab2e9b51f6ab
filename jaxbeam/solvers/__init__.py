"""Numerical solvers that know nothing of rods: the block-tridiagonal factorisation with its inertia
(:mod:`.blocktri`) and the one Newton engine with its step, stopping and Jacobian-reuse policies
(:mod:`.newton`).
"""
