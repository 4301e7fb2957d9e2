"""Base (layer 1): errors, units, lane numbering, paths, atomic files and the validated scenario config; imports no
other layer."""
