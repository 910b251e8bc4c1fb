"""Reading TOML files that people write: type checks that name the file and the field
(`TomlFields`), raising `ScenarioError`. Scenarios, robot profiles and case files use it."""

from __future__ import annotations

import math

from workbench.placement import Placement


class ScenarioError(ValueError):
    """A scenario (or a file it names) that cannot be used: names the source, the field and
    the problem."""

    def __init__(self, source: str, field_name: str, problem: str):
        self.source = source
        self.field = field_name
        self.problem = problem
        super().__init__(f"{source}: {field_name}: {problem}")


class TomlFields:
    """Type checks of parsed TOML that name the field; one instance per file being read.
    Failures raise `error` (a ScenarioError class) naming the file and the field."""

    def __init__(self, source: str, error: type[ScenarioError] = ScenarioError):
        self.source = source
        self.error = error

    def fail(self, field_name: str, problem: str):
        raise self.error(self.source, field_name or "file", problem)

    def keys(self, data: dict, where: str, required: set, optional: set = frozenset()):
        prefix = f"{where}." if where else ""
        for key in data:
            if key not in required | optional:
                known = ", ".join(sorted(required | optional))
                self.fail(f"{prefix}{key}", f"unknown key (expected one of: {known})")
        for key in sorted(required - set(data)):
            self.fail(f"{prefix}{key}", "is missing")

    def table(self, value: object, where: str) -> dict:
        if not isinstance(value, dict):
            self.fail(where, f"must be a table, got {type(value).__name__}")
        return value

    def string(self, value: object, where: str) -> str:
        if not isinstance(value, str) or not value.strip():
            self.fail(where, f"must be a non-empty string, got {value!r}")
        return value

    def integer(self, value: object, where: str) -> int:
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            self.fail(where, f"must be a non-negative integer, got {value!r}")
        return value

    def boolean(self, value: object, where: str) -> bool:
        if not isinstance(value, bool):
            self.fail(where, f"must be true or false, got {value!r}")
        return value

    def number(self, value: object, where: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(where, f"must be a number, got {value!r}")
        if not math.isfinite(value):
            self.fail(where, f"must be finite, got {value!r}")
        return float(value)

    def vector3(self, value: object, where: str) -> tuple[float, float, float]:
        if not isinstance(value, list) or len(value) != 3:
            self.fail(where, f"must be a list of 3 numbers, got {value!r}")
        return tuple(self.number(v, f"{where}[{i}]") for i, v in enumerate(value))

    def placement(self, value: object, where: str) -> Placement:
        value = self.table(value, where)
        self.keys(value, where, required={"xyz"}, optional={"yaw"})
        return Placement(
            self.vector3(value["xyz"], f"{where}.xyz"),
            self.number(value.get("yaw", 0.0), f"{where}.yaw"),
        )
