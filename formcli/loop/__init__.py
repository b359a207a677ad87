"""The closed loop: :mod:`.closed_loop` (``ClosedLoop.step``: every robot's references, QPs,
solves and plant steps of one control step, in control order, with the failure policy) and
:mod:`.perturbations` (the measurement noise, torque disturbances and plant constants the
scenario asks for).

May import: the scenario, the model, the solvers, the compiled kernels, :mod:`formcli.records`,
:mod:`formcli.verdict` and :mod:`formcli.errors`; never the terminal, the log or anything
that runs a loop (the log records a loop, the commands drive one).
"""
