"""The command line (layer 9): ``main`` and one module per command group; it may import every layer below."""
