"""The physical world: geometry, URDF, kinematics, closed-chain plant, sensor, docking contact.

Imports nothing of ``control`` or ``app``.
"""
