"""Sweeps: a grid of cells run resumably into records, on a local process pool or Ray.

``spec`` (the grid and its TOML file), ``plan`` (which cells have valid, current records),
``run`` (the driver: lock, run, write records), ``executors`` (where cells run), ``progress``
(what is printed) and ``cli`` (``benchmark sweep plan|run``).
"""
