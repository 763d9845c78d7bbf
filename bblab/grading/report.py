# grading/report.py - the grades: one row per submission and exercise, as CSV and markdown
"""The result of :func:`bblab.grading.grade`: :class:`GradeRow`, :class:`GradeReport`
(totals, :meth:`GradeReport.to_csv` with the columns :data:`CSV_COLUMNS`,
:meth:`GradeReport.to_markdown`) and the :data:`STATUSES` a row can have.
"""

from __future__ import annotations

import csv
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

__all__ = ["CSV_COLUMNS", "STATUSES", "GradeReport", "GradeRow"]

STATUSES = ("pass", "fail", "error", "timeout", "missing")
"""The possible statuses of a graded exercise."""

CSV_COLUMNS = ("submission", "exercise", "points", "max_points", "status")
"""Columns of the grades CSV, in order."""


def _fmt(x):
    return f"{x:g}"


@dataclass(frozen=True)
class GradeRow:
    """One submission's result on one exercise.

    Attributes
    ----------
    submission : str
        The submission path as given.
    exercise : str
        Exercise id.
    points, max_points : float
        Points earned (``max_points`` on a pass, else 0) and available.
    status : str
        One of :data:`STATUSES`.
    detail : str
        Why it is not a pass ('' for a pass); not in the CSV.
    """

    submission: str
    exercise: str
    points: float
    max_points: float
    status: str
    detail: str = ""


@dataclass(frozen=True)
class GradeReport:
    """Result of :func:`grade`.

    Attributes
    ----------
    reference : str
        The reference notebook path as given.
    exercises : tuple of Exercise
        The reference's exercises, in order.
    submissions : tuple of str
        The submission paths, in the order given.
    rows : tuple of GradeRow
        One per submission and exercise, sorted by submission order then exercise order.
    """

    reference: str
    exercises: tuple
    submissions: tuple
    rows: tuple

    @property
    def max_points(self):
        """Total points available per submission."""
        return sum(e.points for e in self.exercises)

    def totals(self):
        """Points earned per submission: dict of submission -> float, in given order."""
        totals = {s: 0 for s in self.submissions}
        for row in self.rows:
            totals[row.submission] += row.points
        return totals

    def to_csv(self, path):
        """Write the rows to ``path`` with columns :data:`CSV_COLUMNS`; return the path."""
        path = Path(path)
        with path.open("w", newline="", encoding="utf-8") as f:
            writer = csv.writer(f, lineterminator="\n")
            writer.writerow(CSV_COLUMNS)
            for r in self.rows:
                writer.writerow(
                    [r.submission, r.exercise, _fmt(r.points), _fmt(r.max_points), r.status]
                )
        return path

    def to_markdown(self):
        """A short markdown summary: totals per submission, pass rate per exercise."""
        n = len(self.submissions)
        lines = [
            "# Grading summary",
            "",
            (
                f"Reference `{self.reference}`: {len(self.exercises)} exercises worth "
                f"{_fmt(self.max_points)} points; {n} submissions."
            ),
            "",
            "## Submissions",
            "",
            "| submission | points | max | " + " | ".join(STATUSES) + " |",
            "|---|---:|---:|" + "---:|" * len(STATUSES),
        ]
        totals = self.totals()
        for sub in self.submissions:
            counts = Counter(r.status for r in self.rows if r.submission == sub)
            lines.append(
                f"| {sub} | {_fmt(totals[sub])} | {_fmt(self.max_points)} | "
                + " | ".join(str(counts[s]) for s in STATUSES)
                + " |"
            )
        lines += [
            "",
            "## Exercises",
            "",
            "| exercise | points | pass rate | " + " | ".join(STATUSES[1:]) + " |",
            "|---|---:|---:|" + "---:|" * (len(STATUSES) - 1),
        ]
        for ex in self.exercises:
            counts = Counter(r.status for r in self.rows if r.exercise == ex.id)
            rate = f"{counts['pass']}/{n}" + (f" ({100 * counts['pass'] / n:.0f}%)" if n else "")
            lines.append(
                f"| {ex.id} | {_fmt(ex.points)} | {rate} | "
                + " | ".join(str(counts[s]) for s in STATUSES[1:])
                + " |"
            )
        problems = [r for r in self.rows if r.status != "pass"]
        if problems:
            lines += ["", "## Not passed", ""]
            lines += [f"- {r.submission} / {r.exercise}: {r.status} ({r.detail})" for r in problems]
        return "\n".join(lines) + "\n"
