"""The lab in a real browser: JupyterLab started as the README says, driven by Chromium.

One JupyterLab server, started with the README's command plus JupyterLab arguments
(``python tools/dev.py lab --solutions --no-browser --port N --ServerApp.token=...``, with
BBLAB_VENV set to the running venv), serves every test in this module; Playwright drives the
system Chromium (``/usr/bin/chromium``, or ``BBLAB_CHROMIUM``). The tests check that

* no notebook opens already modified (a kernelspec or other metadata JupyterLab rewrites on
  open would mark the tab dirty, and a student closing it would be asked to save);
* notebook 07 runs, its tuner's four sliders render, and moving one redraws the plot and the
  metrics; the slider-to-redraw latency is printed and written to ``build/browser-latency.json``;
* notebook 08 runs its simulated-rig session: the live plot draws, the session finishes and
  its replay (``bblab.plots.animate``) plays,
  with no error or stderr output in any cell run;
* the notebooks on disk are untouched afterwards (autosave is off for the test server).

Skipped with the reason when Chromium or Playwright is missing. On a failure a
screenshot and the server log are in ``build/``.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import secrets
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
import warnings
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = ROOT / "notebooks"
BUILD = ROOT / "build"

pytestmark = pytest.mark.browser

CHROMIUM = os.environ.get("BBLAB_CHROMIUM") or "/usr/bin/chromium"
if not Path(CHROMIUM).exists():
    CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser") or CHROMIUM
if not Path(CHROMIUM).exists():
    pytest.skip(f"the browser test needs Chromium ({CHROMIUM} not found; "
                "Debian: apt-get install chromium)", allow_module_level=True)
sync_api = pytest.importorskip(
    "playwright.sync_api", reason="the browser test needs Playwright for Python (pip install playwright)")

CHROMIUM_ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]
# Generous limits: a loaded 2-core CI host. Waits are on conditions, never fixed sleeps.
SERVER_START_S = 240   # dev.py runs pip first when the venv has no current install of bblab[lab]
KERNEL_IDLE_S = 120
RUN_ALL_S = 240
REDRAW_S = 30
MOVES = 5

STDERR_SELECTOR = '.jp-OutputArea-output[data-mime-type="application/vnd.jupyter.stderr"]'

# JupyterLab user settings for the test server: no autosave (a run notebook must never be
# written back into notebooks/), no news or update check (no network, no toast over cells),
# no windowing.
LAB_SETTINGS = {
    "@jupyterlab/docmanager-extension/plugin.jupyterlab-settings": {"autosave": False},
    "@jupyterlab/apputils-extension/notification.jupyterlab-settings": {
        "checkForUpdates": False, "fetchNews": "false"},
    # every cell stays in the DOM (no virtual scrolling), so locators always find it
    "@jupyterlab/notebook-extension/tracker.jupyterlab-settings": {"windowingMode": "none"},
}


# --- the server ------------------------------------------------------------------------------


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _processes():
    """{pid: (ppid, pgid)} of every live process (Linux /proc; elsewhere empty)."""
    out = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            text = stat.read_text()
        except OSError:
            continue
        fields = text[text.rindex(")") + 2:].split()   # state ppid pgrp ...
        if fields[0] != "Z":
            out[int(stat.parent.name)] = (int(fields[1]), int(fields[2]))
    return out


def _descendants(pid):
    """Every live process below pid."""
    procs = _processes()
    out, todo = [], [pid]
    while todo:
        parent = todo.pop()
        kids = [p for p, (ppid, _) in procs.items() if ppid == parent]
        out += kids
        todo += kids
    return out


def _stop(proc, base_url, token):
    """Shut the server down and leave no process behind: its process group, every process
    below it, and their groups (jupyter_client starts each kernel in a session of its own)."""
    victims = set(_descendants(proc.pid))
    groups = {proc.pid}                    # start_new_session: its group id is its pid
    groups |= {pgid for pid, (_, pgid) in _processes().items() if pid in victims}

    def left():
        return sorted(pid for pid, (_, pgid) in _processes().items()
                      if pid in victims or pgid in groups)

    with contextlib.suppress(OSError):   # the polite way first: kernels are shut down cleanly
        req = urllib.request.Request(f"{base_url}/api/shutdown?token={token}", method="POST")
        urllib.request.urlopen(req, timeout=10).close()
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(timeout=20)
    for sig in (signal.SIGTERM, signal.SIGKILL):   # then the group, always
        for pgid in groups:
            with contextlib.suppress(OSError):
                os.killpg(pgid, sig)
        for pid in left():
            with contextlib.suppress(OSError):
                os.kill(pid, sig)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and (proc.poll() is None or left()):
            time.sleep(0.1)
        if proc.poll() is not None and not left():
            break
    proc.wait(timeout=10)
    assert not left(), f"processes survived the JupyterLab server: {left()}"


def _status(base_url, token):
    try:
        with urllib.request.urlopen(f"{base_url}/api/status?token={token}", timeout=5) as r:
            return r.status == 200 and "started" in json.load(r)
    except (OSError, ValueError):
        return False


def _start(cmd, env, log_path, base_url, token):
    """Start cmd in its own session; return (proc, None) once /api/status answers, or
    (None, returncode) if it exited first."""
    log = open(log_path, "w")  # noqa: SIM115 - closed with the process
    log.write("$ " + " ".join(cmd) + "\n")
    log.flush()
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdin=subprocess.DEVNULL, stdout=log,
                            stderr=subprocess.STDOUT, start_new_session=True)
    proc.log = log
    deadline = time.monotonic() + SERVER_START_S
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            log.close()
            return None, proc.returncode
        if _status(base_url, token):
            return proc, None
        time.sleep(0.5)
    _stop(proc, base_url, token)
    log.close()
    pytest.fail(f"JupyterLab did not answer within {SERVER_START_S} s; log: {log_path}")


@pytest.fixture(scope="module")
def server():
    """One JupyterLab for the module, started the README's way; yields (base_url, token,
    the notebooks' hashes before)."""
    BUILD.mkdir(exist_ok=True)
    before = {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in NOTEBOOKS.glob("*.ipynb")}
    port, token = _free_port(), secrets.token_hex(16)
    base_url = f"http://127.0.0.1:{port}"
    home = Path(tempfile.mkdtemp(prefix="bblab-browser-"))
    for rel, value in LAB_SETTINGS.items():
        f = home / "lab-settings" / rel
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text(json.dumps(value))
    env = dict(os.environ)
    env.pop("MPLBACKEND", None)            # the kernel must use the inline backend
    env.update(
        # dev.py sets up and runs this venv, the one under test (it runs pip in it when its
        # stamp for the lab extra is missing or older than pyproject.toml)
        BBLAB_VENV=str(Path(sys.prefix)),
        BBLAB_PORT="sim",
        BBLAB_LOG_DIR=str(home / "logs"),  # notebook 08's session logs: not into data/logs
        PYTHONPATH=os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])]),
        JUPYTERLAB_SETTINGS_DIR=str(home / "lab-settings"),
        JUPYTERLAB_WORKSPACES_DIR=str(home / "lab-workspaces"),
        JUPYTER_CONFIG_DIR=str(home / "jupyter-config"),
        JUPYTER_RUNTIME_DIR=str(home / "jupyter-runtime"),
        IPYTHONDIR=str(home / "ipython"),
    )
    lab_args = ["--no-browser", "--port", str(port), "--ServerApp.ip=127.0.0.1",
                "--ServerApp.port_retries=0", f"--ServerApp.token={token}",
                "--LabApp.expose_app_in_browser=True"]
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        lab_args.append("--allow-root")    # CI runs as root (dev.py would add it too)
    log_path = BUILD / "browser-jupyterlab.log"
    proc, rc = _start([sys.executable, "tools/dev.py", "lab", "--solutions", *lab_args], env,
                      log_path, base_url, token)
    if proc is None:
        pytest.fail(f"tools/dev.py lab exited with {rc} before JupyterLab answered:\n"
                    f"{log_path.read_text()}")
    try:
        yield base_url, token, before
    finally:
        try:
            _stop(proc, base_url, token)
        finally:
            proc.log.close()
            shutil.rmtree(home, ignore_errors=True)


@pytest.fixture(scope="module")
def page(server):
    base_url, token, _ = server
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            context = browser.new_context(viewport={"width": 1400, "height": 1000})
            page = context.new_page()
            page.set_default_timeout(KERNEL_IDLE_S * 1000)
            page.goto(f"{base_url}/lab?reset&token={token}")
            page.wait_for_function("() => window.jupyterapp && window.jupyterapp.shell",
                                   timeout=KERNEL_IDLE_S * 1000)
            page.evaluate("async () => { await window.jupyterapp.restored; window.__bb = {}; }")
            yield page
        finally:
            browser.close()


# --- JupyterLab, through its exposed application object --------------------------------------

OPEN_JS = """async (path) => {
  const app = window.jupyterapp;
  const panel = await app.commands.execute('docmanager:open', {path, factory: 'Notebook'});
  window.__bb[path] = panel;
  await panel.context.ready;
  await panel.sessionContext.ready;
  app.shell.activateById(panel.id);
  return panel.id;
}"""

# idle, with the kernel's info and spec in (JupyterLab copies both into the notebook's metadata)
KERNEL_READY_JS = """async (path) => {
  const panel = window.__bb[path];
  const kernel = panel.sessionContext.session && panel.sessionContext.session.kernel;
  if (!kernel || kernel.connectionStatus !== 'connected' || kernel.status !== 'idle') return false;
  await kernel.info;
  await kernel.spec;
  return true;
}"""

# JupyterLab has copied the kernel's spec and language info into the notebook's metadata
SETTLED_JS = """async (path) => {
  const panel = window.__bb[path], kernel = panel.sessionContext.session.kernel;
  const spec = await kernel.spec, info = await kernel.info;
  const canon = (v) => JSON.stringify(v, (k, x) => x && typeof x === 'object' && !Array.isArray(x)
    ? Object.fromEntries(Object.entries(x).sort()) : x);
  const ks = panel.model.getMetadata('kernelspec') || {};
  return ks.name === kernel.name && ks.display_name === spec.display_name
    && canon(panel.model.getMetadata('language_info')) === canon(info.language_info);
}"""

DIRTY_JS = """async (path) => {
  const panel = window.__bb[path];
  // the tab's class follows the model on Lumino's next update: two frames
  await new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)));
  const tab = document.querySelector(`.lm-TabBar-tab[data-id="${panel.id}"]`);
  return {model: panel.context.model.dirty, tab: tab ? tab.classList.contains('jp-mod-dirty') : null,
          notebook: panel.context.model.toJSON()};
}"""

CLOSE_JS = """async (path) => {
  const panel = window.__bb[path];
  if (!panel) return;
  delete window.__bb[path];
  panel.context.model.dirty = false;      // never save: the reference notebooks stay as they are
  await panel.sessionContext.shutdown();
  panel.dispose();
}"""

RUN_JS = """async ([path, command, index]) => {
  const app = window.jupyterapp, panel = window.__bb[path];
  app.shell.activateById(panel.id);
  if (index !== null) panel.content.activeCellIndex = index;
  await app.commands.execute(command);
}"""

# 'error' as soon as an error/stderr output shows, 'done' when every code cell in [lo, hi)
# has an execution count and the kernel is idle, else false
RUN_STATE_JS = """([path, lo, hi, selector]) => {
  const panel = window.__bb[path];
  if (panel.node.querySelector(selector)) return 'error';
  const kernel = panel.sessionContext.session && panel.sessionContext.session.kernel;
  const cells = panel.content.widgets.slice(lo, hi === null ? undefined : hi)
    .filter(c => c.model.type === 'code');
  const done = cells.every(c => c.model.executionCount !== null) && kernel && kernel.status === 'idle';
  return done ? 'done' : false;
}"""

CELLS_JS = """(path) => window.__bb[path].content.widgets.map(c => ({
  type: c.model.type, source: c.model.sharedModel.getSource(),
  count: c.model.type === 'code' ? c.model.executionCount : null}))"""

ERRORS_JS = """([path, selector]) => {
  const panel = window.__bb[path];
  return panel.content.widgets.map((c, i) => {
    const bad = [...c.node.querySelectorAll(selector)].map(e => e.innerText);
    const tb = [...c.node.querySelectorAll('.jp-OutputArea-output')]
      .map(e => e.innerText).filter(t => t.includes('Traceback'));
    return bad.length || tb.length ? `cell ${i}: ` + [...bad, ...tb].join('\\n') : null;
  }).filter(Boolean);
}"""


def _differences(a, b, path="", out=None):
    """Where two notebook JSON trees differ (multi-line strings stored as lists compare joined)."""
    out = [] if out is None else out
    if isinstance(a, list) and all(isinstance(x, str) for x in a):
        a = "".join(a)
    if isinstance(b, list) and all(isinstance(x, str) for x in b):
        b = "".join(b)
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            _differences(a.get(k, "<absent>"), b.get(k, "<absent>"), f"{path}.{k}", out)
    elif isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b)):
            _differences(x, y, f"{path}[{i}]", out)
    elif a != b and not (path.endswith(".metadata.trusted") or path.endswith(".attachments")):
        # (toJSON adds the cell trust flag and empty attachments; neither is a change)
        out.append(f"{path or '.'}: {json.dumps(a)[:160]} -> {json.dumps(b)[:160]}")
    return out


@contextlib.contextmanager
def open_notebook(page, name):
    """Open a notebook in JupyterLab and wait for its kernel; afterwards close it unsaved and
    shut the kernel down. A failure inside leaves a screenshot in build/."""
    failed = False
    try:
        page.evaluate(OPEN_JS, name)
        page.wait_for_function(KERNEL_READY_JS, arg=name, polling=250,
                               timeout=KERNEL_IDLE_S * 1000)
        yield
    except BaseException:
        failed = True
        with contextlib.suppress(Exception):
            BUILD.mkdir(exist_ok=True)
            page.screenshot(path=str(BUILD / f"browser-failure-{name}.png"), full_page=True)
        raise
    finally:
        try:
            page.evaluate(CLOSE_JS, name)
        except Exception:
            if not failed:   # never hide the first failure behind a failing close
                raise


def _cell_node(page, name, index):
    """A locator for the index-th cell of the open notebook name."""
    key = f"{name}:{index}"
    page.evaluate("([p, i, key]) => window.__bb[p].content.widgets[i].node"
                  ".setAttribute('data-bb-cell', key)", [name, index, key])
    return page.locator(f'[data-bb-cell="{key}"]')


def _run(page, name, command, lo, hi, index=None):
    """Run a command ('notebook:run-all-cells', ...) and wait until the cells [lo, hi) ran."""
    page.evaluate(RUN_JS, [name, command, index])
    state = page.wait_for_function(RUN_STATE_JS, arg=[name, lo, hi, STDERR_SELECTOR], polling=250,
                                   timeout=RUN_ALL_S * 1000).json_value()
    errors = page.evaluate(ERRORS_JS, [name, STDERR_SELECTOR])
    assert state == "done" and not errors, "\n".join(errors) or state


def _code_cell(cells, text):
    """Index of the first code cell whose source contains text."""
    return next(i for i, c in enumerate(cells) if c["type"] == "code" and text in c["source"])


def _clear_outputs(page, name):
    page.evaluate(RUN_JS, [name, "notebook:clear-all-cell-outputs", None])
    page.wait_for_function("(p) => window.__bb[p].content.widgets.every(c => c.model.type !== "
                           "'code' || (c.model.executionCount === null && c.model.outputs.length === 0))",
                           arg=name, polling=100)


# --- the tests -------------------------------------------------------------------------------

ALL_NOTEBOOKS = sorted(p.name for p in NOTEBOOKS.glob("*.ipynb"))


@pytest.mark.parametrize("name", ALL_NOTEBOOKS)
def test_notebook_opens_unmodified(page, name):
    with open_notebook(page, name):
        # once the kernel is up JupyterLab copies its spec and language info into the metadata;
        # that is what would make an unchanged notebook dirty
        page.wait_for_function(SETTLED_JS, arg=name, polling=100, timeout=KERNEL_IDLE_S * 1000)
        state = page.evaluate(DIRTY_JS, name)
        if not (state["model"] or state["tab"]):
            return
        diff = _differences(json.loads((NOTEBOOKS / name).read_text()), state["notebook"])
        if [d.split(":")[0] for d in diff] == [".metadata.language_info.version"]:
            # The kernel's Python differs from the one that last saved the notebook (JupyterLab
            # copies the running version in): that is the machine, not the notebook; on another
            # Python version every notebook opens modified.
            warnings.warn(f"{name}: saved under another Python ({diff[0]}); opens modified on "
                          "this machine for that reason only", stacklevel=1)
            return
        pytest.fail(f"{name} opens modified (tab marked dirty: {state['tab']}); what JupyterLab "
                    "changed:\n  " + "\n  ".join(diff[:12] or ["?"]))


# the tuner's plot: an ipywidgets Image updated in place (or, in older versions, an <img> that an
# Output widget replaced at every move)
PLOT_SELECTOR = "img.widget-image, .widget-output img"

MOVE_JS = """(node) => {
  // time from the key press to the new plot: keydown (capture) -> the plot <img>'s src changes
  window.__t0 = null; window.__t1 = null;
  const sel = '""" + PLOT_SELECTOR + """';
  const img0 = node.querySelector(sel).getAttribute('src');
  document.addEventListener('keydown', () => { window.__t0 = performance.now(); },
                            {capture: true, once: true});
  const obs = new MutationObserver(() => {
    const img = node.querySelector(sel);
    if (img && img.getAttribute('src') !== img0) { window.__t1 = performance.now(); obs.disconnect(); }
  });
  obs.observe(node, {subtree: true, childList: true, attributes: true, attributeFilter: ['src']});
}"""


def test_gain_tuning_sliders_redraw(page):
    name = "07-gain-tuning.ipynb"
    with open_notebook(page, name):
        _clear_outputs(page, name)
        _run(page, name, "notebook:run-all-cells", 0, None)
        cell = _cell_node(page, name, _code_cell(page.evaluate(CELLS_JS, name), "tuning.tuner("))
        cell.scroll_into_view_if_needed()
        sliders = cell.locator(".jupyter-widgets.widget-slider")
        sliders.nth(3).wait_for(state="visible")
        assert sliders.count() == 4, "the tuner has four sliders (σ, ω, pole 3, pole 4)"
        image, metrics = cell.locator(PLOT_SELECTOR).first, cell.locator(".widget-html pre")
        image.wait_for(state="visible")
        metrics.wait_for(state="visible")
        handle = sliders.nth(0).locator(".noUi-handle")   # σ: 6.00, step 0.1
        readout = sliders.nth(0).locator(".widget-readout")
        start_value = float(readout.inner_text())
        latencies, sources, texts = [], {image.get_attribute("src")}, {metrics.inner_text()}
        for _ in range(MOVES):
            old_text = metrics.inner_text()
            handle.focus()
            page.evaluate(MOVE_JS, cell.element_handle())
            page.keyboard.press("ArrowRight")
            ms = page.wait_for_function(
                "() => window.__t0 !== null && window.__t1 !== null && window.__t1 - window.__t0",
                polling=50, timeout=REDRAW_S * 1000).json_value()
            page.wait_for_function("([el, old]) => el.innerText !== old",
                                   arg=[metrics.element_handle(), old_text], polling=50,
                                   timeout=REDRAW_S * 1000)
            latencies.append(ms / 1000)
            sources.add(image.get_attribute("src"))
            texts.add(metrics.inner_text())
        assert float(readout.inner_text()) == pytest.approx(start_value + 0.1 * MOVES), (
            "each arrow key moves σ one step")
        assert len(sources) == len(texts) == MOVES + 1, "every move draws a new plot and metrics"
        errors = page.evaluate(ERRORS_JS, [name, STDERR_SELECTOR])
        assert not errors, "\n".join(errors)
    median = statistics.median(latencies)
    BUILD.mkdir(exist_ok=True)
    (BUILD / "browser-latency.json").write_text(json.dumps({
        "notebook": name, "slider": "sigma", "moves": MOVES, "median_s": round(median, 4),
        "latencies_s": [round(x, 4) for x in latencies],
    }, indent=1) + "\n")
    print(f"slider-to-redraw latency: median {1000 * median:.0f} ms over {MOVES} moves "
          f"({', '.join(f'{1000 * x:.0f}' for x in latencies)} ms)")
    assert median < 30


def test_rig_session_runs(page):
    name = "08-rig-session.ipynb"
    with open_notebook(page, name):
        _clear_outputs(page, name)
        cells = page.evaluate(CELLS_JS, name)
        session = _code_cell(cells, "rig.step_experiment(")
        # The simulated-rig cells only: the firmware-in-the-loop cell (simavr, a built sketch)
        # and what follows are left out; then the cell that closes the rig.
        fil = _code_cell(cells, "fil.missing_tools()")
        close = _code_cell(cells, "rig.close()")
        assert session < fil < close
        _run(page, name, "notebook:run-all-above", 0, fil, index=fil)
        cell = _cell_node(page, name, session)
        cell.scroll_into_view_if_needed()
        cell.locator(".jp-OutputArea-output img").first.wait_for(state="visible")
        text = cell.locator(".jp-OutputArea").inner_text()
        assert "frames; dropped 0, corrupt 0" in text and "overshoot" in text, text
        # the session replayed from its log (bblab.plots.animate): the player shows a frame,
        # and Play moves it on
        player = _cell_node(page, name, _code_cell(cells, "plots.animate(")).locator(".animation")
        player.scroll_into_view_if_needed()
        frame = player.locator("img")
        frame.wait_for(state="visible")
        first = frame.get_attribute("src")
        assert first.startswith("data:image/png;base64,"), first[:40]
        player.locator('button[title="Play"]').click()
        page.wait_for_function("([el, old]) => el.getAttribute('src') !== old",
                               arg=[frame.element_handle(), first], polling=50,
                               timeout=REDRAW_S * 1000)
        player.locator('button[title="Pause"]').click()
        assert int(player.locator("input.anim-slider").input_value()) > 0
        _run(page, name, "notebook:run-cell", close, close + 1, index=close)
        text = _cell_node(page, name, close).locator(".jp-OutputArea").inner_text()
        assert "frames received" in text, text


def test_notebooks_on_disk_untouched(server):
    before = server[2]
    after = {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in NOTEBOOKS.glob("*.ipynb")}
    assert after == before, "the browser session changed notebooks/ on disk"
