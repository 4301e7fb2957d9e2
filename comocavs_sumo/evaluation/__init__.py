"""Evaluation (layer 7): the controller registry, the paper's protocol over seeds, metrics, traces, tables and the
benchmark."""
