"""User-facing errors: the CLI prints them as one paragraph and exits 2, without a traceback."""

from __future__ import annotations

import re
from pathlib import Path

from pydantic import ValidationError

_FIELD_PREFIX = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*): (.*)$", re.DOTALL)


class UserError(Exception):
    """An error the user can fix; ``str()`` is the whole message."""

    exit_code = 2


class ScenarioError(UserError):
    """A scenario file that cannot be used, with every problem found in it."""

    def __init__(self, path: Path | str, problems: list[str]) -> None:
        self.path = Path(path)
        self.problems = problems
        super().__init__(self._format())

    def _format(self) -> str:
        if len(self.problems) == 1:
            return f"{self.path}: {self.problems[0]}"
        lines = [f"{self.path}: {len(self.problems)} problems:"]
        lines += [f"  - {p}" for p in self.problems]
        return "\n".join(lines)

    @classmethod
    def from_validation(cls, path: Path | str, exc: ValidationError) -> ScenarioError:
        problems = []
        for err in exc.errors():
            location = ".".join(str(part) for part in err["loc"]) or "(top level)"
            message = err["msg"].removeprefix("Value error, ")
            # A model-level check names its field first ("control_horizon: ..."): move it
            # into the location so every message reads "section.field: problem".
            named = _FIELD_PREFIX.match(message) if err["type"] == "value_error" else None
            if named:
                location = f"{location}.{named[1]}" if err["loc"] else named[1]
                message = named[2]
            if err["type"] == "extra_forbidden":
                message = "unknown key; remove it or check its spelling against `formcli schema`"
            elif err["type"] == "missing":
                message = "required field is missing"
            elif "input" in err and err["type"] not in ("model_type",):
                found = repr(err["input"])
                if len(found) <= 60:
                    message += f" (found {found})"
            problems.append(f"{location}: {message}")
        return cls(path, problems)
