"""Geometry (layer 2): the CPM Lab map and the precomputed ring track (projection, lane arc lengths, kernel tables)."""
