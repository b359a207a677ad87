"""Solver registry: built-in backends by name, third-party ones by entry point.

Third-party solvers register a ``Solver`` subclass (or a factory taking ``**options``) in the
entry-point group ``formcli.solvers``::

    [project.entry-points."formcli.solvers"]
    mysolver = "mypackage.module:MySolver"

Backends are imported only when asked for, so a missing optional dependency costs nothing
until that solver is requested, and then raises ``SolverUnavailable`` with the fix.

Built in (each in a module of its own, listed whether installed or not): ``sdn``; ``osqp`` and
``proxsuite`` (their own interfaces, set-up kept between calls); ``cvxpy`` (a parametrised
problem, canonicalised once); and through qpsolvers ``daqp``, ``clarabel``, ``highs``, ``scs``,
``piqp``, ``quadprog``. Any other qpsolvers backend whose Python package is importable here
is registered under its qpsolvers name (``ecos``, ``cvxopt``, ``qpalm``, ...) with the
backend's default settings (``qpsolvers_.generic``).
"""

from __future__ import annotations

import importlib
import importlib.util
from collections.abc import Callable, Collection
from dataclasses import dataclass
from functools import cache
from importlib.metadata import PackageNotFoundError, entry_points, version
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import SolverSetupError

if TYPE_CHECKING:  # (numpy, for `formcli solvers` and `--help`, only when a solver is made)
    from .base import Solver
    from .problem import QP

ENTRY_POINT_GROUP = "formcli.solvers"

# name -> ("module:attribute", pip package that provides the backend)
_BUILTIN: dict[str, tuple[str, str]] = {
    "sdn": ("formcli.solvers.sdn:SDNSolver", "formcli"),
    "osqp": ("formcli.solvers.osqp_:OSQPSolver", "osqp"),
    "proxsuite": ("formcli.solvers.proxsuite_:ProxsuiteSolver", "proxsuite"),
    "cvxpy": ("formcli.solvers.cvxpy_:CvxpySolver", "cvxpy"),
    "daqp": ("formcli.solvers.daqp_:DAQPSolver", "daqp"),
    "clarabel": ("formcli.solvers.clarabel_:ClarabelSolver", "clarabel"),
    "highs": ("formcli.solvers.highs_:HiGHSSolver", "highspy"),
    "scs": ("formcli.solvers.scs_:SCSSolver", "scs"),
    "piqp": ("formcli.solvers.piqp_:PIQPSolver", "piqp"),
    "quadprog": ("formcli.solvers.quadprog_:QuadprogSolver", "quadprog"),
}
#: Built-in backends whose package formcli's extra ``backends`` installs (pyproject.toml);
#: clarabel, highs and scs come with cvxpy, daqp with the base install.
BACKENDS_EXTRA = frozenset({"piqp", "quadprog"})


def install_hint(name: str, package: str) -> str:
    """How to install the package of solver ``name``: the extra where it is in one."""
    if name in BACKENDS_EXTRA:
        return '`pip install "formcli[backends]"` (from a clone: `pip install ".[backends]"`)'
    return f"`pip install {package}`"


def short_note(name: str, package: str) -> str:
    """The note of a built-in solver that is not installed, in ``formcli solvers``' table
    (one line at 80 columns; the whole reason is in ``--json``)."""
    if name in BACKENDS_EXTRA:
        return "extra [backends]"
    return f"pip install {package}"


# The other qpsolvers (4.13) backends: qpsolvers name -> the module qpsolvers imports for it.
# Registered only when that module is importable (checked without importing it).
_QPSOLVERS_OTHERS: dict[str, str] = {
    "copt": "coptpy",
    "cvxopt": "cvxopt",
    "ecos": "ecos",
    "gurobi": "gurobipy",
    "hpipm": "hpipm_python",
    "jaxopt_osqp": "jaxopt",
    "kvxopt": "kvxopt",
    "mosek": "mosek",
    "nppro": "nppro",
    "pdhcg": "pdhcg",
    "pyqpmad": "pyqpmad",
    "qpalm": "qpalm",
    "qpax": "qpax",
    "qpoases": "qpoases",
    "qpswift": "qpSWIFT",
    "qtqp": "qtqp",
    "sip": "sip_qp_python",
}


class SolverUnavailable(RuntimeError):
    """The named solver is registered but cannot be loaded here: its package is missing, or
    the backend is broken (a plugin whose module raises on import, say)."""


class UnknownSolver(KeyError):
    """No solver is registered under the name."""

    def __str__(self) -> str:  # KeyError quotes its message otherwise
        return str(self.args[0])


@dataclass(frozen=True)
class SolverEntry:
    """Where a solver comes from and how to load it."""

    name: str
    target: str
    package: str
    source: str  # "builtin", "qpsolvers" (another qpsolvers backend) or "plugin"
    argument: str | None = None  # the target is a factory called with this argument

    def load(self) -> Callable[..., Solver]:
        """The solver class (or factory taking ``**options``).

        Raises
        ------
        SolverUnavailable
            The backend's package cannot be imported here, or the backend is broken: its
            module raises on import, lacks the attribute, or the attribute is not callable.
            The message names the solver, where it comes from (a plugin's entry point) and
            the original error.
        """
        module_name, _, attr = self.target.partition(":")
        try:
            module = importlib.import_module(module_name)
            factory = getattr(module, attr)
            if self.argument is not None:
                factory = factory(self.argument)
        except ImportError as exc:
            if self.source == "plugin":
                raise SolverUnavailable(self._broken(exc)) from exc
            if self.source == "qpsolvers":
                install = f"`pip install qpsolvers[{self.name}]`"
            else:
                install = install_hint(self.name, self.package)
            raise SolverUnavailable(
                f"solver '{self.name}' needs the Python package '{self.package}', which could "
                f"not be imported ({exc}); install it with {install}"
            ) from exc
        except Exception as exc:  # a broken backend: raises on import, attribute missing...
            raise SolverUnavailable(self._broken(exc)) from exc
        if not callable(factory):
            problem = TypeError(f"{self.target} is a {type(factory).__name__}, not callable")
            raise SolverUnavailable(self._broken(problem))
        return factory

    def _broken(self, exc: BaseException) -> str:
        """The message of a backend that fails to load: who, from where, what went wrong."""
        if self.source == "plugin":
            where = (
                f"plugin solver '{self.name}' (entry point '{self.name} = {self.target}', "
                f"package '{self.package}')"
            )
            fix = f"fix or uninstall the package '{self.package}'"
        else:
            where = f"solver '{self.name}' ({self.target}, package '{self.package}')"
            fix = f"reinstall it with `pip install --force-reinstall {self.package}`"
        return f"{where} cannot be loaded: {type(exc).__name__}: {exc}; {fix}"

    def version(self) -> str | None:
        """Installed version of the distribution behind the solver, or None."""
        try:
            return version(self.package)
        except (PackageNotFoundError, ValueError):
            return None


@dataclass(frozen=True)
class SolverInfo:
    """What `formcli solvers` shows for one registered solver."""

    name: str
    source: str  # "builtin", "qpsolvers" or "plugin"
    package: str  # distribution that provides the backend
    available: bool
    version: str | None
    warm_start: bool | None  # None: unknown (the backend could not be loaded)
    reason: str  # why it is unavailable; "" when available


def _entries() -> dict[str, SolverEntry]:
    return _scan()[0]


def _scan() -> tuple[dict[str, SolverEntry], list[str]]:
    """Every registered solver by name, and a warning for each plugin entry point that is
    ignored because its name is taken (by a built-in, a qpsolvers backend or a plugin found
    before it)."""
    found = {
        name: SolverEntry(name, target, package, "builtin")
        for name, (target, package) in _BUILTIN.items()
    }
    qpsolvers = _importable("qpsolvers")
    for name, module in _QPSOLVERS_OTHERS.items():
        if qpsolvers and _importable(module):
            found[name] = SolverEntry(
                name, "formcli.solvers.qpsolvers_:generic", module, "qpsolvers", argument=name
            )
    ignored: list[str] = []
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        module = ep.value.partition(":")[0].strip()
        package = ep.dist.name if ep.dist is not None else module.split(".")[0]
        entry = SolverEntry(ep.name, ep.value, package, "plugin")
        taken = found.get(ep.name)
        if taken is None:
            found[ep.name] = entry
        elif taken != entry:
            owner = {
                "builtin": f"the built-in solver '{ep.name}'",
                "qpsolvers": f"the qpsolvers backend '{ep.name}'",
            }.get(
                taken.source, f"the plugin '{ep.name} = {taken.target}' (package '{taken.package}')"
            )
            ignored.append(
                f"plugin solver '{ep.name}' (entry point '{ep.name} = {ep.value}', package "
                f"'{package}') is ignored: {owner} has that name and is used instead; give the "
                "plugin's entry point another name"
            )
    return found, ignored


def ignored_plugins(names: Collection[str] | None = None) -> list[str]:
    """Warnings about plugin entry points ignored because their name is taken (all of them,
    or those of ``names``): ``formcli solvers`` and runs print them."""
    _, ignored = _scan()
    if names is None:
        return ignored
    return [w for w in ignored if any(w.startswith(f"plugin solver '{n}' ") for n in names)]


def registered_solvers() -> dict[str, SolverEntry]:
    """Every registered solver, available or not, by name."""
    return _entries()


# Warm-start support of the built-in backends, so that listing them need not import them
# (cvxpy alone takes seconds); tests/solvers/test_registry.py checks it against the classes.
_BUILTIN_WARM_START: dict[str, bool] = {
    "sdn": True,
    "osqp": True,
    "proxsuite": True,
    "cvxpy": False,
    "daqp": True,
    "clarabel": False,
    "highs": False,
    "scs": True,
    "piqp": False,
    "quadprog": False,
}


# What `_module_imports` reads from the built-in adapters, so that listing them need not
# parse ten files (about 6 ms of `formcli solvers`); tests/solvers/test_registry.py checks it
# against the files.
_ADAPTER_IMPORTS: dict[str, tuple[str, ...]] = {
    "formcli.solvers.sdn": ("math", "sys", "threading", "time", "collections", "types", "numpy"),
    "formcli.solvers.osqp_": ("numpy", "osqp", "scipy"),
    "formcli.solvers.proxsuite_": ("typing", "numpy", "proxsuite"),
    "formcli.solvers.cvxpy_": ("warnings", "typing", "cvxpy", "numpy"),
    "formcli.solvers.daqp_": ("daqp", "numpy"),
    "formcli.solvers.clarabel_": ("clarabel", "qpsolvers"),
    "formcli.solvers.highs_": ("os", "sys", "highspy"),
    "formcli.solvers.scs_": ("qpsolvers", "scs"),
    "formcli.solvers.piqp_": ("piqp", "qpsolvers"),
    "formcli.solvers.quadprog_": ("qpsolvers", "quadprog"),
}


def _module_imports(module: str, known: bool = True) -> tuple[str, ...] | None:
    """The top-level packages that ``module``'s absolute imports at its top level name, in
    order (read from its source, nothing imported; ``known``: from ``_ADAPTER_IMPORTS`` when
    it lists the module); None when the module is not found."""
    try:
        spec = importlib.util.find_spec(module)
    except (ImportError, ValueError):
        spec = None
    if spec is None or spec.origin is None:
        return None
    if known and module in _ADAPTER_IMPORTS:
        return _ADAPTER_IMPORTS[module]
    import ast

    tree = ast.parse(Path(spec.origin).read_text(encoding="utf-8"))
    names = []
    for node in tree.body:
        if isinstance(node, ast.Import):
            names += [alias.name.split(".")[0] for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module != "__future__":
            names.append(node.module.split(".")[0])
    return tuple(dict.fromkeys(names))


def _missing_modules(target: str) -> list[str] | None:
    """The absolute top-level imports of the module of ``target`` that are not installed
    (found by ``importlib.util.find_spec``, nothing imported); None when that module itself
    is not found."""
    names = _module_imports(target.partition(":")[0])
    if names is None:
        return None
    return [name for name in names if not _importable(name)]


def solver_infos(import_backends: bool = False) -> list[SolverInfo]:
    """Every registered solver with its availability, version and warm-start support.

    Built-in backends are checked without importing them: available when the modules their
    adapter imports are installed (``find_spec``), with the installed distribution's version.
    ``import_backends=True`` imports every backend instead (slow: cvxpy alone takes
    seconds), which also catches an installed package that fails to import. Plugins and
    the other qpsolvers backends are always imported.
    """
    return _infos(_entries(), import_backends)


def solver_listing(import_backends: bool = False) -> tuple[list[SolverInfo], list[str]]:
    """``solver_infos`` and ``ignored_plugins`` from one scan of the entry points (what
    ``formcli solvers`` prints)."""
    found, ignored = _scan()
    return _infos(found, import_backends), ignored


def _infos(found: dict[str, SolverEntry], import_backends: bool) -> list[SolverInfo]:
    infos = []
    for name, entry in found.items():
        if not import_backends and entry.source == "builtin" and name in _BUILTIN_WARM_START:
            infos.append(_builtin_info(name, entry))
            continue
        try:
            factory = entry.load()
        except Exception as exc:  # a broken plugin must not break the listing
            reason = str(exc) if isinstance(exc, SolverUnavailable) else entry._broken(exc)
            infos.append(SolverInfo(name, entry.source, entry.package, False, None, None, reason))
            continue
        warm = getattr(factory, "supports_warm_start", None)
        infos.append(
            SolverInfo(
                name,
                entry.source,
                entry.package,
                True,
                entry.version(),
                None if warm is None else bool(warm),
                "",
            )
        )
    return infos


def _builtin_info(name: str, entry: SolverEntry) -> SolverInfo:
    missing = _missing_modules(entry.target)
    if missing is None or missing:
        what = f"module '{missing[0]}' is not installed" if missing else "its adapter is missing"
        reason = (
            f"solver '{name}' needs the Python package '{entry.package}' ({what}); install it "
            f"with {install_hint(name, entry.package)}"
        )
        return SolverInfo(name, entry.source, entry.package, False, None, None, reason)
    warm = _BUILTIN_WARM_START[name]
    return SolverInfo(name, entry.source, entry.package, True, entry.version(), warm, "")


def _importable(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


def available_solvers() -> list[str]:
    """Names of the registered solvers whose backend imports on this machine."""
    names = []
    for name, entry in _entries().items():
        try:
            entry.load()
        except SolverUnavailable:
            continue
        names.append(name)
    return names


def get_solver(name: str = "sdn", **options: Any) -> Solver:
    """Create the solver registered as ``name`` with backend ``options``.

    Raises
    ------
    UnknownSolver
        No solver has that name.
    SolverUnavailable
        The solver's backend package is not installed, or the backend is broken (see
        ``SolverEntry.load``).
    """
    entries = _entries()
    if name not in entries:
        known = ", ".join(sorted(entries))
        raise UnknownSolver(f"unknown solver '{name}'; registered solvers: {known}")
    return entries[name].load()(**options)


# ----------------------------------------------------------- making and checking a solver
# The errors below name the scenario field a solver comes from (``loc``), so that a file's
# problems are reported at their line; ``None`` means the command line (``--solver``).


def solver_factory(name: str, name_loc: tuple | None) -> Callable[..., Solver]:
    """What ``get_solver(name, **options)`` calls, looked up once: the lookup scans the
    installed packages' entry points, milliseconds that every instance would pay again."""
    try:
        entries = registered_solvers()
        if name not in entries:
            get_solver(name)  # raises UnknownSolver with the registry's message
        return entries[name].load()
    except (UnknownSolver, SolverUnavailable) as exc:
        raise SolverSetupError(str(exc), name_loc) from None


def make_solver(
    name: str,
    options: dict,
    name_loc: tuple | None,
    options_loc: tuple | None,
    factory: Callable[..., Solver] | None = None,
) -> Solver:
    try:
        return get_solver(name, **options) if factory is None else factory(**options)
    except (UnknownSolver, SolverUnavailable) as exc:
        raise SolverSetupError(str(exc), name_loc) from None
    except (TypeError, ValueError) as exc:  # options the backend rejects
        message = f"solver '{name}' rejects these options ({_one_line(exc)})"
        raise SolverSetupError(message, options_loc) from None
    except Exception as exc:  # a broken third-party backend: not a crash either
        message = f"solver '{name}' cannot be created ({type(exc).__name__}: {_one_line(exc)})"
        raise SolverSetupError(message, name_loc) from None


@cache
def probe_qp() -> QP:
    """A one-variable QP that any solver must solve (x = 0.5)."""
    import numpy as np

    from .problem import QP

    return QP(W=np.eye(1), c=np.array([-1.0]), E=np.eye(1), l=np.array([-1.0]), h=np.array([1.0]))


def check_solver(
    name: str,
    options: dict,
    name_loc: tuple | None = None,
    options_loc: tuple | None = None,
    factory: Callable[..., Solver] | None = None,
) -> None:
    """Make a solver and solve :func:`probe_qp` with it, in an instance of its own: some
    backends only read their options when they first solve. ``factory``, when given, is the
    registry's factory of ``name`` (``get_solver`` looks it up otherwise).

    A backend's ``probe_settings`` (an iteration bound a one-variable QP never reaches) replace
    its own for the probe where ``options`` do not set them, so that options that keep it
    from converging cost a second, not a minute. The probe fails when the solve raises, or
    when its result says the backend could not work with the options: status ``error`` (a
    backend's exception, caught by its wrapper), a status naming invalid settings, or no
    finite answer. A finite answer that did not meet the tolerance (``max_iter: 1``) is a
    legitimate outcome of valid options and passes.

    Raises
    ------
    SolverSetupError
        Unknown or unavailable solver, or options it rejects (now or at its first solve).
    """
    solver = make_solver(name, options, name_loc, options_loc, factory)
    if getattr(solver, "checks_options_when_made", False):
        return  # (its __init__ rejected any bad option; the SDN's probe would load numba)
    for setting, value in getattr(solver, "probe_settings", {}).items():
        if setting not in options:
            solver.settings[setting] = value
    try:
        result = solver.solve(probe_qp())
    except Exception as exc:
        message = (
            f"solver '{name}' fails on a one-variable QP with these options ({_one_line(exc)})"
        )
        raise SolverSetupError(message, options_loc) from None
    problem = _probe_problem(result)
    if problem:
        message = f"solver '{name}' cannot solve a one-variable QP with these options ({problem})"
        raise SolverSetupError(message, options_loc)


def _probe_problem(result: Any) -> str:
    """Why the probe's ``result`` shows unusable options, or "" when it does not."""
    status = str(getattr(result, "status", ""))
    info = getattr(result, "info", None) or {}
    if status.startswith("error"):
        detail = info.get("error") if isinstance(info, dict) else None
        return f"status {status}: {_one_line(detail)}" if detail else f"status {status}"
    if "invalid" in status.lower():
        return f"status {status}"
    import numpy as np

    x = np.asarray(getattr(result, "x", np.nan), dtype=float)
    if x.shape != (probe_qp().n,) or not np.all(np.isfinite(x)):
        return f"status {status}, no finite answer"
    return ""


def _one_line(error: object, most: int = 300) -> str:
    """A backend's error text on one line (pybind11 errors span several), at most ``most``
    characters."""
    text = " ".join(str(error).split())
    return text if len(text) <= most else text[: most - 3] + "..."
