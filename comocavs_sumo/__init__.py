"""comocavs-sumo: CoMoCAVs / CDGMP lane-change decisions and motion control on a SUMO co-simulation.

Public units are lab metres, seconds and radians; public lane numbers follow the paper
(0 = left/outer lane, 1 = right/inner lane). See :mod:`comocavs_sumo.base.units` and
:mod:`comocavs_sumo.base.lanes` for the only places where SUMO's conventions appear.
"""

__version__ = "0.1.0"
