"""Control (layer 4): the controller interface, per-lane gaps, the safety shield, the rule driver and SUMO's lane-change
models."""
