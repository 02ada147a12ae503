"""What a reader did with a dataset: how many items loaded, which files it skipped and why, what was missing.

The convention shared by every reader: it takes ``strict: bool = False``. In strict mode the first
problem raises its :class:`~hyperlora_core.errors.InputError`. Otherwise the problem is recorded
here and the reader goes on with the good files, so that one corrupt file among 29,000 does not stop
a job, yet nothing is dropped silently. Call :meth:`ReadReport.problem` at the point of each
rejection; it does the raising or recording for you.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

from ..errors import InputError
from ..arrays import PROBLEM_MISSING


@dataclass(frozen=True)
class Skipped:
    """One rejected item: ``source`` (file, ``file:line`` or ``file#row``), the full ``reason``
    message, and ``kind``, the short problem name it is counted under (defaults to ``reason``)."""

    source: str
    reason: str
    kind: str = ""

    def __post_init__(self) -> None:
        if not self.kind:
            object.__setattr__(self, "kind", self.reason)


@dataclass
class ReadReport:
    """Outcome of reading a dataset.

    ``loaded`` counts items handed out, ``skipped`` lists rejected items, ``missing`` lists ids that
    an index (split file, name dictionary) promises but whose file does not exist. ``filtered``
    counts items left out by design rather than by fault (e.g. HumanML3D caption segments outside
    the frame range, as the reference loader drops them); ``notes`` holds remarks that are not
    problems (a quirk of the real data that was worked around, which of several files was used).
    """

    loaded: int = 0
    skipped: list[Skipped] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)
    filtered: int = 0
    notes: list[str] = field(default_factory=list)

    @property
    def problems(self) -> int:
        """Number of problems: skipped items plus missing ids."""
        return len(self.skipped) + len(self.missing)

    @property
    def ok(self) -> bool:
        """True when nothing was skipped and nothing was missing."""
        return self.problems == 0

    def problem(self, error: InputError, strict: bool) -> None:
        """Raise ``error`` in strict mode, else record it as a skipped item and return."""
        if strict:
            raise error
        self.skipped.append(Skipped(error.source, str(error), error.problem))

    def add_missing(self, item: str, source: str, strict: bool, *, expected: str | None = None) -> None:
        """Record ``item`` (an id) as listed but absent; in strict mode raise for ``source`` instead."""
        if strict:
            raise InputError(source, PROBLEM_MISSING, field=f"id {item}", expected=expected)
        self.missing.append(item)

    def note(self, text: str) -> None:
        """Add a remark that is not a problem (kept once)."""
        if text not in self.notes:
            self.notes.append(text)

    def counts(self) -> dict[str, int]:
        """Skipped items per problem kind, most frequent first."""
        return dict(Counter(s.kind for s in self.skipped).most_common())

    def merge(self, other: "ReadReport") -> "ReadReport":
        """Add ``other``'s counts and lists into this report and return it (for multi-source reads)."""
        self.loaded += other.loaded
        self.skipped.extend(other.skipped)
        self.missing.extend(other.missing)
        self.filtered += other.filtered
        for text in other.notes:
            self.note(text)
        return self

    def summary(self, examples: int = 5) -> str:
        """A few human-readable lines: loaded count, skipped counts per kind, missing count with examples."""
        lines = [f"loaded: {self.loaded}"]
        if self.skipped:
            per_kind = ", ".join(f"{kind}: {n}" for kind, n in self.counts().items())
            lines.append(f"skipped: {len(self.skipped)} ({per_kind})")
        else:
            lines.append("skipped: 0")
        if self.missing:
            shown = ", ".join(self.missing[:examples])
            more = ", ..." if len(self.missing) > examples else ""
            lines.append(f"missing: {len(self.missing)} listed but without a file (e.g. {shown}{more})")
        else:
            lines.append("missing: 0")
        if self.filtered:
            lines.append(f"filtered: {self.filtered} left out by the frame-range filter")
        lines.extend(f"note: {text}" for text in self.notes)
        return "\n".join(lines)

    def details(self, limit: int = 10) -> list[str]:
        """The full messages of the first ``limit`` skipped items (for logs and the CLI)."""
        return [s.reason for s in self.skipped[:limit]]
