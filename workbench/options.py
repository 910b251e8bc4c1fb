"""Options that check themselves: the ranges of the stages' numeric options.

Every options dataclass (`GraspOptions`, `CarryOptions`, ...) declares the range of its
numeric fields in a one-line `__post_init__`::

    def __post_init__(self) -> None:
        check_ranges(self, max_iterations=AT_LEAST_ONE, time_limit=POSITIVE)

so that a value out of range is refused where the options are made, whoever makes them
(the command line's ``--set``, the page's inputs, a script), with an `OptionError` naming
the field. Every other numeric field must still be a finite number: NaN never silently
means "no limit". `None` (no limit, where a field allows it), bools and nested options
(which check themselves) are left alone.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass


class OptionError(ValueError):
    """An option out of its range: `name` is the option, `problem` what is wrong with it."""

    def __init__(self, name: str, problem: str):
        super().__init__(f"{name}: {problem}")
        self.name = name
        self.problem = problem


@dataclass(frozen=True)
class Range:
    """The values a number may take: from `low` to `high`, each end included unless open."""

    low: float = -math.inf
    high: float = math.inf
    low_open: bool = False
    high_open: bool = False

    def contains(self, value: float) -> bool:
        above = value > self.low if self.low_open else value >= self.low
        below = value < self.high if self.high_open else value <= self.high
        return above and below

    def __str__(self) -> str:
        bounds = []
        if self.low > -math.inf:
            bounds.append(f"{'more than' if self.low_open else 'at least'} {self.low:g}")
        if self.high < math.inf:
            bounds.append(f"{'less than' if self.high_open else 'at most'} {self.high:g}")
        return " and ".join(bounds) or "any finite number"

    def check(self, name: str, value: float) -> None:
        """Raise `OptionError` unless `value` is a finite number in this range."""
        if not math.isfinite(value):
            raise OptionError(name, f"must be a finite number, not {value!r}")
        if not self.contains(value):
            raise OptionError(name, f"must be {self}, not {value!r}")


ANY = Range()
POSITIVE = Range(0.0, low_open=True)
NON_NEGATIVE = Range(0.0)
AT_LEAST_ONE = Range(1)
FRACTION = Range(0.0, 1.0)
"""A probability or a share, ends included."""


def check_ranges(options: object, **ranges: Range) -> None:
    """Check every numeric field of the dataclass `options`: finite, and within its range
    in `ranges` (field name -> Range) when it has one. Raises `OptionError` naming
    ``<Class>.<field>``; a range for a field the class does not have is a `TypeError`."""
    names = [field.name for field in dataclasses.fields(options)]
    unknown = set(ranges) - set(names)
    if unknown:
        raise TypeError(f"{type(options).__name__} has no option {', '.join(sorted(unknown))}")
    for name in names:
        value = getattr(options, name)
        if isinstance(value, numbers.Real) and not isinstance(value, bool):
            ranges.get(name, ANY).check(f"{type(options).__name__}.{name}", value)
