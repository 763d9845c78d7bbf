# grading/execute.py - run a submission in a fresh Jupyter kernel with a per-cell timeout
"""Executing a submission (step 3 of :func:`bblab.grading.grade`).

``_execute`` runs cells 0..last of a prepared notebook in a new kernel (nbclient,
``allow_errors``, a per-cell timeout) and says where it stopped and why. It runs in the
worker threads of :func:`bblab.grading.grade`; the ``_Run`` they share holds the stop flag
and the live kernels' pids, so that Ctrl-C kills every kernel at once. Nothing here is
public: :func:`bblab.grading.grade` is the way in.
"""

from __future__ import annotations

import asyncio
import logging
import os
import signal
import subprocess
import threading

__all__ = []

_SKIP_TAG = "skip-execution"  # nbclient's default skip tag; NBVAL_SKIP cells get it

# nbclient logs each timeout and dead kernel at ERROR; the grades' details already say it
_NBCLIENT_LOG = logging.getLogger("bblab.grading.nbclient")
_NBCLIENT_LOG.addHandler(logging.NullHandler())
_NBCLIENT_LOG.propagate = False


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
