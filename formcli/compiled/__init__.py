"""The kernels compiled ahead of time: :mod:`.aot` loads the extension ``formcli._aot`` (built
at install) and says whether it may be used here, :mod:`.build` compiles it (``setup.py``
runs it while ``pip install`` builds the package).

May import: :mod:`formcli.errors` and :mod:`formcli.records` only. The model's and the solvers'
kernel modules sit above this folder and ask :func:`.aot.load` when they are imported; the
build knows them by the module names in :data:`.aot.KERNELS` alone and imports them by name.
"""
