"""The run's MCAP log: :mod:`.writer` (the file's life cycle: ``.partial``, finalising,
signals), :mod:`.files` (no links, exclusive create, lock, name limits, publish),
:mod:`.encoders` (the messages of each topic), :mod:`.schema` (the ``formcli.*`` message
types), :mod:`.mcap` (packing them), :mod:`.topics` (names shared with the reader),
:mod:`.epoch` (the log times' epoch), :mod:`.run_info` (the metadata a log starts with),
:mod:`.recording` (a loop's steps written and judged as they come), :mod:`.live` (the same
channels served to Foxglove while the run goes), :mod:`.reader` (read back, summarised,
streamed) and :mod:`.plot` (the figures of a log).

May import: the terminal, the loop and everything below them; never the comparison, the
sweep or the CLI.
"""
