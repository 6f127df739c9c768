"""The paper's algorithms as plain numpy/scipy: sensing, fractional admittance, ARSMC.

Imports nothing of ``robot`` or ``app``.
"""
