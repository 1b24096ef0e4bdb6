"""Exception hierarchy of the solver.

Every exception subclasses a builtin, so ``except ValueError`` still catches bad input.
Bad *input* raises; a numerical failure inside a sweep becomes a result with a status.
"""

from __future__ import annotations

from dataclasses import dataclass


class SolverInputError(ValueError):
    """An input to the solver is invalid; the message names the field and the reason."""


@dataclass(frozen=True)
class Problem:
    """One problem found while validating an input.

    Attributes
    ----------
    location : str
        Where the problem is: ``"row 12, column nx"`` for CSV, a JSON path such as
        ``"load_cases[0].cells.normal[17]"`` for JSON, or a field path for other inputs.
    message : str
        What is wrong, with the offending value.
    """

    location: str
    message: str

    def __str__(self) -> str:
        return f"{self.location}: {self.message}"


class LtcaFormatError(SolverInputError):
    """LTCA data failed validation; ``problems`` lists every problem found, in file order."""

    def __init__(self, problems: list[Problem], max_listed: int = 50) -> None:
        self.problems = list(problems)
        shown = "\n".join(f"  {p}" for p in self.problems[:max_listed])
        more = len(self.problems) - max_listed
        tail = f"\n  ... and {more} more" if more > 0 else ""
        super().__init__(f"invalid LTCA data ({len(self.problems)} problems):\n{shown}{tail}")
