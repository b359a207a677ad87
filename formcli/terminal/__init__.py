"""What formcli shows on a terminal, shared by the commands and by the libraries that print:
:mod:`.console` (consoles sized from ``COLUMNS`` or the terminal, the ``error:`` exit, the one
rule for output paths), :mod:`.tables` (tables split by concern to fit the width),
:mod:`.signals` (SIGINT/SIGTERM while a command runs) and :mod:`.warmup` (the first-run
compile notice of the loop's kernels, and what numba really did).

May import: the loop and everything below it (:mod:`.warmup` compiles the loop's kernels for
the types a step calls them with); never the log, the comparison, the sweep or the CLI, which
print through it. Nothing here imports rich's consoles before the first print.
"""
