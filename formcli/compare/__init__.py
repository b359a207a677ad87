"""``formcli compare``: the same QPs solved by several solvers, and one closed loop per solver
(:mod:`.comparison`), with the reference's own answers judged (:mod:`.reference`; see
docs/COMPARE.md). The command is :mod:`formcli.cli.compare`.

May import: the log, the terminal, the loop and everything below them; never the sweep or the
CLI.
"""


def __getattr__(name: str) -> object:
    # formcli.compare was the module formcli.compare.comparison until issue 19: its names,
    # for one release
    from formcli._moved import moved_attribute

    return moved_attribute(__name__, name, "formcli.compare.comparison")
