"""The lower computer: leg references in -> output gate -> leg servo at 1 kHz -> drives.

It reports the measured legs and the raw sensor wrench (``interface``: :class:`LegCommand`,
:class:`Measured`, :class:`LinkStatus`, the :class:`LowerComputer` protocol). The embedded
implementation (``embedded``) has the simulated plant behind it; the UDP one talks to a
lower computer across the link (app/link/). The upper computer (app/upper/loop.py) never knows
which it has.
"""
