"""Simulation (layer 3): snapshots, the bicycle model, collisions, placement, the SUMO net and the one module that talks
to libsumo."""
