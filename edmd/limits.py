"""The engine's default skins and event cap: constants that edmd.simulation uses and
edmd.budget estimates with (here, so that neither imports the other)."""

#: Neighbour-list skins chosen when none is given (CPU-time scans in docs/performance.md): the
#: settled bed runs twice as fast on lists of skin 0.25 as on cells; a dense bulk fluid
#: (phi > 0.35) is fastest with 0.45 (flat within 3 % from 0.4 to 0.5); a dilute fluid is
#: cheaper on cells. The skin changes the cost only: trajectories are bitwise the same.
BED_SKIN = 0.25
DENSE_BULK_SKIN = 0.45
DENSE_BULK_PHI = 0.35

#: Default cap on events in one advance: far above any healthy interval, low enough to stop a
#: collapse within minutes rather than never.
DEFAULT_EVENT_CAP = 2_000_000_000
