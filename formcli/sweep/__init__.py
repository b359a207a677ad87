"""``formcli sweep``: many runs of one scenario (grids and random samples of its fields) on
Dask distributed, with one results row per case in Parquet, and their plots.

Modules: :mod:`.paths` (dotted paths into a scenario), :mod:`.spec` (sweep files and their
cases), :mod:`.case` (one case, run by a worker), :mod:`.results` (the Parquet file),
:mod:`.runner` (the Dask client), :mod:`.command` (the CLI command), :mod:`.plot` (figures of
a sweep directory).
"""
