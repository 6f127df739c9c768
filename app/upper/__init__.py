"""The upper computer: sensing, FVDAC, planning and leg references every 5 ms, the
loop that runs them (runtime, pacing, supervisor) and what it is commanded with. It talks
to its lower computer only through app/lower/interface.py."""
