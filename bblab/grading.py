# bblab.grading: grade student notebooks against a reference by re-running them.
"""Instructor grading of exercise notebooks.

An **exercise** in a reference notebook is one or more cells tagged ``solution`` (the
student's answer) followed by a check cell tagged ``graded``, which prints a deterministic
verdict. The graded cell's metadata may carry ``points`` (``metadata["points"]`` or
``metadata["bblab"]["points"]``; default 1). The exercise id is
``metadata["bblab"]["exercise"]`` if given, else the graded cell's id (nbformat >= 4.5),
else ``ex<N>`` (N = 1-based ordinal among the graded cells).

:func:`grade` grades each submission in four steps:

1. **Match** the reference's tagged cells in the submission: by cell id when both
   notebooks have cell ids, else by ordinal among the cells with the same tag. Only the
   reference's tags count; tags added or removed in a submission are ignored.
2. **Judge the structure.** An exercise whose graded cell or any solution cell is absent
   is ``missing``. An exercise whose cells are out of order (a solution cell at or after
   its graded cell, or cells inverted with respect to another exercise; both members of an
   inverted pair count) is also ``missing``, with the detail ``cells out of order``.
3. **Restore and execute.** Every matched graded cell gets back the reference's source and
   metadata (students cannot tamper with checks); outputs are cleared; cells marked
   ``NBVAL_SKIP`` are not run, as under ``pytest --nbval``. The notebook then runs in a
   fresh ``python3`` kernel (nbclient, ``allow_errors``, a per-cell timeout, working
   directory = the reference's directory) up to the last graded cell. An exception in an
   earlier cell does not stop the later cells. Up to ``jobs`` submissions run at once,
   each in its own kernel process; a thread pool drives them (the driving side only relays
   kernel messages, so threads suffice, and they avoid multiprocessing's pitfalls with
   ``spawn`` from notebooks or stdin and ``fork`` with threads). Ctrl-C kills the live
   kernels at once.
4. **Compare** each graded cell's new output with the reference's stored output. A graded
   cell whose own output is an error is ``error``; a cell timeout kills the kernel, and the
   exercise it belongs to and all later ones are ``timeout``; a dead kernel makes the
   remaining exercises ``error``.

Output comparison reuses nbval (:mod:`nbval.plugin`): ``coalesce_streams`` (merge streams,
apply ``\\r``/``\\b``), ``IPyNbCell.compare_outputs`` with its ``sanitize`` and
``format_output_compare`` (run unbound on a small stand-in object, since they are methods
of a pytest item), and ``find_comment_markers`` / ``find_metadata_tags`` for
``# NBVAL_IGNORE_OUTPUT`` (the output is not compared: the cell passes if it ran without
error), ``# NBVAL_RAISES_EXCEPTION`` and ``# NBVAL_SKIP``. As nbval does, images, metadata
and execution counts are ignored; in addition, only what a check prints is compared:
stdout stream text, ``text/plain`` of results and displays, and an expected error's name
and value, each stripped of leading and trailing whitespace (stderr, e.g. warnings, and
rich representations are ignored).

Known limit: checks run in the student's kernel, so a student who redefines the check
function in a solution cell can still fool it; the restored source only guards the check
cell itself.
"""

from __future__ import annotations

import asyncio
import copy
import csv
import logging
import math
import os
import signal
import subprocess
import threading
import types
from collections import Counter, OrderedDict
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import nbformat
from nbval.plugin import (
    IPyNbCell,
    coalesce_streams,
    find_comment_markers,
    find_metadata_tags,
    get_sanitize_patterns,
    nocolors,
)

from bblab.student import GRADED_TAG, SOLUTION_TAG, has_tag, student_version

__all__ = [
    "CSV_COLUMNS",
    "STATUSES",
    "Comparison",
    "Exercise",
    "GradeReport",
    "GradeRow",
    "compare_outputs",
    "grade",
    "graded_cells",
    "read_sanitize_file",
    "student_version",
]

STATUSES = ("pass", "fail", "error", "timeout", "missing")
"""The possible statuses of a graded exercise."""

CSV_COLUMNS = ("submission", "exercise", "points", "max_points", "status")
"""Columns of the grades CSV, in order."""

_SKIP_TAG = "skip-execution"  # nbclient's default skip tag; NBVAL_SKIP cells get it
_OUT_OF_ORDER = "cells out of order"

# nbclient logs each timeout and dead kernel at ERROR; the grades' details already say it
_NBCLIENT_LOG = logging.getLogger(__name__ + ".nbclient")
_NBCLIENT_LOG.addHandler(logging.NullHandler())
_NBCLIENT_LOG.propagate = False


@dataclass(frozen=True)
class Exercise:
    """One graded cell of the reference notebook and the solution cells before it.

    Attributes
    ----------
    id : str
        Exercise id used in the grades (see the module docstring).
    ordinal : int
        1-based position among the reference's graded cells.
    points : float
        Points for a pass.
    cell_id : str or None
        The graded cell's nbformat id.
    solution_ids : tuple of (str or None)
        Ids of the ``solution`` cells between the previous graded cell and this one.
    solution_ordinals : tuple of int
        Their 1-based positions among the reference's ``solution`` cells.
    cell : dict
        The reference graded cell (source, metadata, stored outputs).
    check_output : bool
        False if the cell is marked ``NBVAL_IGNORE_OUTPUT``.
    expect_error : bool
        True if the cell is marked ``NBVAL_RAISES_EXCEPTION`` / ``raises-exception``.
    """

    id: str
    ordinal: int
    points: float
    cell_id: str | None
    solution_ids: tuple
    solution_ordinals: tuple
    cell: dict = field(repr=False, compare=False)
    check_output: bool = True
    expect_error: bool = False


def _nbval_options(cell):
    """nbval's options for a cell (metadata tags, then comment markers, as nbval does)."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        options = dict(find_metadata_tags(cell.get("metadata", {})))
        options.update(find_comment_markers(cell.get("source", "")))
    return options


def _points(cell, name):
    meta = cell.get("metadata", {})
    bb = meta.get("bblab", {}) if isinstance(meta.get("bblab", {}), dict) else {}
    value = meta.get("points", bb.get("points", 1))
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    if not ok or not math.isfinite(value) or value < 0:
        raise ValueError(
            f"graded cell {name!r}: metadata points = {value!r} is out of range; "
            "allowed: a finite number >= 0"
        )
    return value


def graded_cells(nb):
    """The exercises of a reference notebook.

    Parameters
    ----------
    nb : nbformat.NotebookNode
        A reference notebook (nbformat 4), normally with stored outputs.

    Returns
    -------
    list of Exercise
        One per cell tagged ``graded``, in notebook order.

    Raises
    ------
    ValueError
        If a ``graded`` cell is not a code cell, has invalid ``points``, is marked
        ``NBVAL_SKIP``, has an error output without ``NBVAL_RAISES_EXCEPTION``, or two
        exercises share an id.

    Examples
    --------
    >>> from nbformat.v4 import new_notebook, new_code_cell, new_output
    >>> nb = new_notebook(cells=[
    ...     new_code_cell("x = 2 + 2", metadata={"tags": ["solution"]}, id="sol-sum"),
    ...     new_code_cell("print('✓' if x == 4 else 'hint: add')", id="check-sum",
    ...                   metadata={"tags": ["graded"], "points": 2}, execution_count=2,
    ...                   outputs=[new_output("stream", name="stdout", text="✓\\n")])])
    >>> [(e.id, e.points, e.solution_ids) for e in graded_cells(nb)]
    [('check-sum', 2, ('sol-sum',))]
    """
    exercises = []
    pending_ids, pending_ordinals = [], []
    n_solution = 0
    for cell in nb.cells:
        if has_tag(cell, SOLUTION_TAG):
            n_solution += 1
            pending_ids.append(cell.get("id"))
            pending_ordinals.append(n_solution)
        if not has_tag(cell, GRADED_TAG):
            continue
        ordinal = len(exercises) + 1
        bb = cell.get("metadata", {}).get("bblab", {})
        name = (bb.get("exercise") if isinstance(bb, dict) else None) or cell.get("id")
        name = str(name) if name else f"ex{ordinal}"
        if cell.cell_type != "code":
            raise ValueError(
                f"graded cell {name!r} is a {cell.cell_type} cell; allowed: a code cell"
            )
        options = _nbval_options(cell)
        if options.get("skip"):
            raise ValueError(f"graded cell {name!r} is marked NBVAL_SKIP; a graded cell must run")
        check = options.get("check", True)
        expect_error = bool(options.get("check_exception", False))
        if not expect_error and any(o.get("output_type") == "error" for o in cell.outputs):
            raise ValueError(
                f"graded cell {name!r} has an error in its stored output; fix the reference "
                "or mark the cell NBVAL_RAISES_EXCEPTION"
            )
        if check and cell.get("execution_count") is None and not cell.outputs:
            raise ValueError(
                f"graded cell {name!r} has no stored output; execute the reference first "
                "(or mark the cell NBVAL_IGNORE_OUTPUT)"
            )
        exercises.append(
            Exercise(
                id=name,
                ordinal=ordinal,
                points=_points(cell, name),
                cell_id=cell.get("id"),
                solution_ids=tuple(pending_ids),
                solution_ordinals=tuple(pending_ordinals),
                cell=copy.deepcopy(cell),
                check_output=bool(check),
                expect_error=expect_error,
            )
        )
        pending_ids, pending_ordinals = [], []
    dupes = [k for k, n in Counter(e.id for e in exercises).items() if n > 1]
    if dupes:
        raise ValueError(f"exercise ids {dupes} are used twice; allowed: unique ids")
    return exercises


# --- comparison (nbval) ----------------------------------------------------------------


class _NbvalItem:
    """Stand-in for nbval's ``IPyNbCell`` so its comparison methods run without pytest."""

    colors = nocolors
    compare_outputs = IPyNbCell.compare_outputs
    format_output_compare = IPyNbCell.format_output_compare
    _nbval_sanitize = IPyNbCell.sanitize

    def __init__(self, sanitize_patterns=()):
        skip = (
            "metadata",
            "traceback",
            "prompt_number",
            "output_type",
            "name",
            "execution_count",
            "image/png",
            "image/jpeg",
        )  # nbval's defaults
        self.parent = types.SimpleNamespace(
            skip_compare=skip, sanitize_patterns=OrderedDict(sanitize_patterns)
        )
        self.comparison_traceback = []
        # format_output_compare asks pytest for a diff; with no pytest, nbval's fallback
        self.config = None
        self.ihook = types.SimpleNamespace(pytest_assertrepr_compare=lambda **kw: [])

    def sanitize(self, s):
        s = self._nbval_sanitize(s)
        return s.strip() if isinstance(s, str) else s


def _comparable(outputs):
    """What a check prints, as nbval-style outputs (see the module docstring)."""
    outs = coalesce_streams([nbformat.from_dict(copy.deepcopy(dict(o))) for o in outputs])
    kept = []
    for out in outs or []:
        kind = out.get("output_type")
        if kind == "stream" and out.get("name") == "stdout":
            kept.append(
                nbformat.from_dict(
                    {"output_type": "stream", "name": "stdout", "text": out.get("text", "")}
                )
            )
        elif kind in ("execute_result", "display_data") and "text/plain" in out.get("data", {}):
            kept.append(
                nbformat.from_dict(
                    {"output_type": kind, "data": {"text/plain": out.data["text/plain"]}}
                )
            )
        elif kind == "error":
            kept.append(
                nbformat.from_dict(
                    {"output_type": "error", "ename": out.get("ename"), "evalue": out.get("evalue")}
                )
            )
    return kept


def read_sanitize_file(path):
    """The ``(regex, replacement)`` pairs of an nbval sanitize file.

    Parameters
    ----------
    path : str or os.PathLike
        A file in nbval's ``--nbval-sanitize-with`` format (``regex: ...`` and
        ``replace: ...`` line pairs).

    Returns
    -------
    list of (str, str)
        The pairs, in file order, for ``sanitize_patterns`` of :func:`grade`.

    Raises
    ------
    FileNotFoundError
        If ``path`` does not exist.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> f = pathlib.Path(tempfile.mkdtemp()) / "sanitize.cfg"
    >>> _ = f.write_text("regex: [0-9.]+ s\\nreplace: T s\\n")
    >>> read_sanitize_file(f)
    [('[0-9.]+ s', 'T s')]
    """
    return list(get_sanitize_patterns(Path(path).read_text(encoding="utf-8")))


@dataclass(frozen=True)
class Comparison:
    """Result of :func:`compare_outputs`.

    Attributes
    ----------
    same : bool
        True if the outputs agree under nbval's rules.
    explanation : str
        nbval's description of the first difference ('' when ``same``).
    """

    same: bool
    explanation: str = ""

    def __bool__(self):
        return self.same


def compare_outputs(actual, reference, *, sanitize_patterns=()):
    """Compare a cell's new outputs with stored reference outputs, as nbval does.

    Parameters
    ----------
    actual, reference : list of dict
        nbformat output dicts (``stream``, ``execute_result``, ``display_data``,
        ``error``).
    sanitize_patterns : sequence of (str, str)
        Extra nbval sanitizer ``(regex, replacement)`` pairs applied to both sides.

    Returns
    -------
    Comparison
        Truthy if they agree: same stdout text, ``text/plain`` and error name/value, after
        merging streams and stripping whitespace (stderr, images and counts are ignored).

    Examples
    --------
    >>> from nbformat.v4 import new_output
    >>> ok = new_output("stream", name="stdout", text="✓\\n")
    >>> bool(compare_outputs([new_output("stream", name="stdout", text="✓")], [ok]))
    True
    >>> bool(compare_outputs([new_output("stream", name="stdout", text="hint: add")], [ok]))
    False
    """
    item = _NbvalItem(sanitize_patterns)
    same = item.compare_outputs(_comparable(actual), _comparable(reference))
    return Comparison(bool(same), "" if same else "\n".join(map(str, item.comparison_traceback)))


# --- matching ---------------------------------------------------------------------------


def _has_ids(cells):
    return bool(cells) and all(c.get("id") for c in cells)


def _locate(sub, exercises, ref_has_ids):
    """Submission cell index of each exercise's graded and solution cells (None = absent)."""
    by_id = ref_has_ids and _has_ids(sub.cells)
    if by_id:
        index = {}
        for i, cell in enumerate(sub.cells):
            index.setdefault(cell.get("id"), i)  # first occurrence of a duplicated id
        find_graded = lambda ex: index.get(ex.cell_id)
        find_solutions = lambda ex: [index.get(s) for s in ex.solution_ids]
    else:
        graded = [i for i, c in enumerate(sub.cells) if has_tag(c, GRADED_TAG)]
        solutions = [i for i, c in enumerate(sub.cells) if has_tag(c, SOLUTION_TAG)]

        def nth(seq, n):
            return seq[n - 1] if n <= len(seq) else None

        find_graded = lambda ex: nth(graded, ex.ordinal)
        find_solutions = lambda ex: [nth(solutions, n) for n in ex.solution_ordinals]
    return {ex.id: (find_graded(ex), find_solutions(ex)) for ex in exercises}


def _structure(exercises, located):
    """Exercise id -> detail for exercises that are missing or out of order."""
    problems = {}
    present = []
    for ex in exercises:
        g, sols = located[ex.id]
        if g is None:
            problems[ex.id] = "graded cell missing"
        elif None in sols:
            problems[ex.id] = "solution cell missing"
        elif sols != sorted(sols) or any(s >= g for s in sols):
            problems[ex.id] = _OUT_OF_ORDER
        else:
            present.append((ex.id, min(sols + [g]), g))
    for a, (id_a, _, g_a) in enumerate(present):
        for id_b, start_b, _ in present[a + 1 :]:
            if start_b <= g_a:  # a later exercise starts before an earlier one is checked
                problems[id_a] = problems[id_b] = _OUT_OF_ORDER
    return problems


# --- execution (runs in a worker thread) -------------------------------------------------


class _Run:
    """What the worker threads of one :func:`grade` call share: a stop flag and live kernels."""

    def __init__(self):
        self.stop = threading.Event()
        self.pids = set()
        self.lock = threading.Lock()

    def interrupt(self):
        """Stop the workers: kill every live kernel so that no thread waits for a timeout."""
        self.stop.set()
        with self.lock:
            for pid in self.pids:
                try:
                    os.kill(pid, getattr(signal, "SIGKILL", signal.SIGTERM))
                except OSError:
                    pass


async def _run_cells(run, nb, last, timeout, kernel_name, cwd, startup_timeout):
    from nbclient import NotebookClient
    from nbclient.exceptions import CellTimeoutError, DeadKernelError

    client = NotebookClient(
        nb,
        timeout=timeout,
        startup_timeout=startup_timeout,
        kernel_name=kernel_name,
        allow_errors=True,
        interrupt_on_timeout=False,
        shutdown_kernel="immediate",
        record_timing=False,
        skip_cells_with_tag=_SKIP_TAG,
        resources={"metadata": {"path": cwd}},
        log=_NBCLIENT_LOG,
    )
    stop, started, pid = (None, None, ""), False, None
    try:
        async with client.async_setup_kernel(stderr=subprocess.DEVNULL):  # kernel chatter
            started = True
            pid = getattr(getattr(client.km, "provisioner", None), "pid", None)
            with run.lock:
                run.pids.add(pid)
            for index in range(last + 1):
                if run.stop.is_set():
                    stop = index, "error", "grading was interrupted"
                    break
                try:
                    await client.async_execute_cell(
                        nb.cells[index], index, execution_count=client.code_cells_executed + 1
                    )
                except CellTimeoutError:
                    stop = index, "timeout", f"cell {index} ran past the {timeout:g} s timeout"
                    break
                except DeadKernelError:
                    stop = index, "error", f"the kernel died in cell {index}"
                    break
                except Exception as exc:  # noqa: BLE001 - nbclient failed on this cell; go on
                    stop = index, "error", f"cell {index} could not run: {exc!r}"
                    break
    except Exception as exc:  # noqa: BLE001 - a kernel that cannot start grades as error
        if not started:  # nothing ran
            return 0, "error", f"the kernel failed to start: {exc!r}"
        # else: shutting down a hung or dead kernel failed; the results stand
    finally:
        with run.lock:  # the kernel is gone; never signal a reused pid
            run.pids.discard(pid)
    return stop


def _execute(run, nb, last, timeout, kernel_name, cwd, startup_timeout):
    """Worker thread: run cells 0..last of ``nb`` in a new kernel; (outputs, stop info)."""
    stop = asyncio.run(_run_cells(run, nb, last, timeout, kernel_name, cwd, startup_timeout))
    outputs = {
        i: [dict(o) for o in c.get("outputs", [])]
        for i, c in enumerate(nb.cells)
        if c.cell_type == "code"
    }
    return outputs, stop


# --- report -----------------------------------------------------------------------------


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


# --- grading ----------------------------------------------------------------------------


def _read_notebook(path):
    return nbformat.read(os.fspath(path), as_version=4)


def _prepare(sub, exercises, ref_has_ids):
    """Structural problems, restored notebook and index of the last graded cell to run."""
    located = _locate(sub, exercises, ref_has_ids)
    problems = _structure(exercises, located)
    nb = copy.deepcopy(sub)
    for ex in exercises:
        g = located[ex.id][0]
        if g is not None:
            cell = copy.deepcopy(ex.cell)
            cell.outputs, cell.execution_count = [], None
            if "id" in nb.cells[g]:
                cell["id"] = nb.cells[g]["id"]
            elif "id" in cell:
                del cell["id"]
            nb.cells[g] = cell
    for cell in nb.cells:
        if cell.cell_type == "code" and _nbval_options(cell).get("skip"):
            tags = cell.metadata.setdefault("tags", [])
            if _SKIP_TAG not in tags:
                tags.append(_SKIP_TAG)
    wanted = [located[ex.id][0] for ex in exercises if ex.id not in problems]
    return located, problems, nb, (max(wanted) if wanted else None)


def _judge(ex, outputs, sanitize_patterns):
    errors = [o for o in outputs if o.get("output_type") == "error"]
    if errors and not ex.expect_error:
        err = errors[0]
        return "error", f"{err.get('ename')}: {err.get('evalue')}".strip()
    if not ex.check_output:
        return "pass", ""
    if compare_outputs(outputs, ex.cell.outputs, sanitize_patterns=sanitize_patterns):
        return "pass", ""
    got = " ".join(
        "".join(o.get("text", ""))
        if o.get("output_type") == "stream"
        else str(o.get("data", {}).get("text/plain", o.get("evalue", "")))
        for o in _comparable(outputs)
    ).strip()
    got = got if len(got) <= 80 else got[:77] + "..."
    return "fail", f"output differs from the reference; got {got!r}"


def _check_kernel(kernel_name):
    from jupyter_client.kernelspec import KernelSpecManager, NoSuchKernel

    try:
        KernelSpecManager().get_kernel_spec(kernel_name)
    except NoSuchKernel:
        raise ValueError(
            f"kernel_name = {kernel_name!r} is not an installed Jupyter kernel; allowed: one "
            "of jupyter_client.kernelspec.find_kernel_specs() (install one with "
            "`python -m ipykernel install --user --name python3`)"
        ) from None


def grade(
    reference,
    submissions,
    *,
    timeout=60,
    jobs=None,
    kernel_name="python3",
    startup_timeout=60,
    cwd=None,
    sanitize_patterns=(),
):
    """Grade submitted notebooks against a reference notebook.

    Parameters
    ----------
    reference : str or os.PathLike
        The executed reference notebook (with stored outputs of its graded cells).
    submissions : sequence of (str or os.PathLike)
        Student notebooks; unreadable ones get ``missing`` for every exercise.
    timeout : float
        Per-cell execution timeout (s), > 0.
    jobs : int or None
        Parallel worker processes, >= 1; None means ``min(2, os.cpu_count())``.
    kernel_name : str
        Jupyter kernel to run submissions in.
    startup_timeout : float
        Kernel start timeout (s), > 0.
    cwd : str or os.PathLike or None
        Working directory of the kernels; None means the reference's directory.
    sanitize_patterns : sequence of (str, str)
        Extra nbval sanitizer ``(regex, replacement)`` pairs.

    Returns
    -------
    GradeReport
        One row per submission and exercise (see the module docstring for the statuses).

    Raises
    ------
    FileNotFoundError
        If the reference or a submission file does not exist.
    ValueError
        If the reference has no graded cell or an invalid one (see :func:`graded_cells`),
        ``timeout``, ``startup_timeout`` or ``jobs`` is out of range, or the kernel is not
        installed.

    Examples
    --------
    A submission without the exercise's cells is ``missing`` (and needs no kernel):

    >>> import tempfile, pathlib, nbformat
    >>> from nbformat.v4 import new_notebook, new_code_cell, new_output
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> ref = new_notebook(cells=[
    ...     new_code_cell("x = 2 + 2", metadata={"tags": ["solution"]}),
    ...     new_code_cell("print('✓' if x == 4 else 'hint: add')", id="sum",
    ...                   metadata={"tags": ["graded"]}, execution_count=2,
    ...                   outputs=[new_output("stream", name="stdout", text="✓\\n")])])
    >>> nbformat.write(ref, d / "ref.ipynb")
    >>> nbformat.write(new_notebook(), d / "empty.ipynb")
    >>> report = grade(d / "ref.ipynb", [d / "empty.ipynb"], timeout=5, jobs=1)
    >>> [(r.exercise, r.points, r.max_points, r.status) for r in report.rows]
    [('sum', 0, 1, 'missing')]
    """
    reference = Path(reference)
    if not reference.is_file():
        raise FileNotFoundError(f"reference notebook {str(reference)!r} does not exist")
    subs = [os.fspath(s) for s in submissions]
    for s in subs:
        if not Path(s).is_file():
            raise FileNotFoundError(f"submission {s!r} does not exist")
    dupes = [s for s, n in Counter(os.path.abspath(s) for s in subs).items() if n > 1]
    if dupes:
        raise ValueError(f"submissions {dupes} are given twice; allowed: each file once")
    for name, value in (("timeout", timeout), ("startup_timeout", startup_timeout)):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ValueError(f"{name} = {value!r} is out of range; allowed: finite and > 0 (s)")
    if jobs is None:
        jobs = min(2, os.cpu_count() or 1)
    if not isinstance(jobs, int) or isinstance(jobs, bool) or jobs < 1:
        raise ValueError(f"jobs = {jobs!r} is out of range; allowed: an integer >= 1")
    try:
        ref_nb = _read_notebook(reference)
    except (
        OSError,
        ValueError,
        KeyError,
        TypeError,
        AttributeError,
        nbformat.ValidationError,
    ) as exc:
        raise ValueError(
            f"reference {str(reference)!r} is not a readable notebook: {exc}"
        ) from None
    exercises = graded_cells(ref_nb)
    if not exercises:
        raise ValueError(f"reference {str(reference)!r} has no cell tagged {GRADED_TAG!r}")
    _check_kernel(kernel_name)
    tagged = [c for c in ref_nb.cells if has_tag(c, GRADED_TAG) or has_tag(c, SOLUTION_TAG)]
    ref_has_ids = _has_ids(tagged)
    cwd = os.fspath(cwd) if cwd is not None else os.fspath(reference.resolve().parent)

    plans, futures = {}, {}
    for k, s in enumerate(subs):
        try:
            plans[k] = _prepare(_read_notebook(s), exercises, ref_has_ids)
        except Exception as exc:  # noqa: BLE001 - a broken submission must not stop the run
            plans[k] = exc
    runnable = [k for k, p in plans.items() if not isinstance(p, Exception) and p[3] is not None]
    results = {}
    if runnable:
        # Each submission runs in its own kernel process; threads only relay its messages.
        run = _Run()
        with ThreadPoolExecutor(max_workers=min(jobs, len(runnable))) as pool:
            for k in runnable:
                _, _, nb, last = plans[k]
                futures[k] = pool.submit(
                    _execute, run, nb, last, timeout, kernel_name, cwd, startup_timeout
                )
            try:
                for k, fut in futures.items():
                    try:
                        results[k] = fut.result()
                    except Exception as exc:  # noqa: BLE001 - the worker itself failed; go on
                        results[k] = ({}, (0, "error", f"grading worker failed: {exc!r}"))
            except BaseException:  # Ctrl-C: leave no kernel running, wait for no timeout
                pool.shutdown(wait=False, cancel_futures=True)
                run.interrupt()
                raise

    rows = []
    for k, s in enumerate(subs):
        plan = plans[k]
        if isinstance(plan, Exception):
            detail = f"not a readable notebook: {type(plan).__name__}"
            rows += [GradeRow(s, e.id, 0, e.points, "missing", detail) for e in exercises]
            continue
        located, problems, _, _ = plan
        outputs, (stop_at, stop_status, stop_detail) = results.get(k, ({}, (None, None, "")))
        for ex in exercises:
            g = located[ex.id][0]
            if ex.id in problems:
                status, detail = "missing", problems[ex.id]
            elif stop_at is not None and g >= stop_at:
                status, detail = stop_status, stop_detail
            else:
                status, detail = _judge(ex, outputs.get(g, []), sanitize_patterns)
            rows.append(
                GradeRow(s, ex.id, ex.points if status == "pass" else 0, ex.points, status, detail)
            )
    return GradeReport(os.fspath(reference), tuple(exercises), tuple(subs), tuple(rows))
