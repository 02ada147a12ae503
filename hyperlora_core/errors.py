"""One error type for bad user input, so every rejection names where, what was expected, what was found."""
from __future__ import annotations


class InputError(ValueError):
    """Bad input from a user file or argument.

    ``source`` is the file (or argument) at fault, ``field`` the part of it, ``expected`` and
    ``found`` say what should have been there and what was. The message carries all four so a
    log line alone is enough to fix the input.
    """

    def __init__(self, source: str, problem: str, *, field: str | None = None,
                 expected: str | None = None, found: str | None = None):
        self.source = str(source)
        self.problem = problem
        self.field = field
        self.expected = expected
        self.found = found
        parts = [f"{self.source}: {problem}"]
        if field is not None:
            parts.append(f"field {field}")
        if expected is not None:
            parts.append(f"expected {expected}")
        if found is not None:
            parts.append(f"found {found}")
        super().__init__("; ".join(parts))
