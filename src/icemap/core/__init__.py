"""Pure per-frame algorithms of the paper: arrays in, small result objects out.

Nothing in this package reads or writes files, prints, plots, or knows about dask.
"""
