"""tools/dev.py: argument pass-through, root, install only when needed, student versions.

No network and no real JupyterLab: dev.py is imported from its path, its ``run`` helper and the
venv creation are replaced, and ROOT/VENV point into a temporary folder.
"""
import importlib.util
import json
import re
import shutil
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    tomllib = pytest.importorskip("tomli")


def load_dev():
    spec = importlib.util.spec_from_file_location("bblab_tools_dev", REPO / "tools" / "dev.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


class Recorder:
    """Stands for dev.run: records every command, succeeds."""

    def __init__(self):
        self.calls = []

    def __call__(self, *cmd, **kw):
        self.calls.append([str(c) for c in cmd])
        return 0

    def pip_calls(self):
        return [c for c in self.calls if c[1:3] == ["-m", "pip"]]

    def jupyter_calls(self):
        return [c for c in self.calls if c[1:3] == ["-m", "jupyterlab"]]

    def warm_calls(self):
        return [c for c in self.calls if c[1:2] == ["-c"] and "warm()" in c[2]]


@pytest.fixture
def dev(tmp_path, monkeypatch):
    """dev.py on a fake checkout in tmp_path: a pyproject, two notebooks, a venv made on demand."""
    mod = load_dev()
    root = tmp_path / "repo"
    (root / "notebooks").mkdir(parents=True)
    (root / "pyproject.toml").write_text('[project]\nname = "bblab"\n')
    for name in ("00-a.ipynb", "01-b.ipynb"):
        (root / "notebooks" / name).write_text("{}")
    monkeypatch.setattr(mod, "ROOT", root)
    monkeypatch.setattr(mod, "VENV", root / ".venv")
    monkeypatch.setattr(mod, "is_root", lambda: False)
    monkeypatch.delenv("CI", raising=False)

    def fake_create_venv():
        py = mod.venv_python()
        py.parent.mkdir(parents=True, exist_ok=True)
        py.write_text("")
        mod.venvs_created = getattr(mod, "venvs_created", 0) + 1

    monkeypatch.setattr(mod, "create_venv", fake_create_venv)
    rec = Recorder()
    monkeypatch.setattr(mod, "run", rec)
    mod.rec = rec
    return mod


def skip_student_generation(dev, monkeypatch):
    monkeypatch.setattr(dev, "ensure_student_versions", lambda py: ([], []))


# --- 1. pass-through --------------------------------------------------------------------------

def test_lab_passes_unknown_arguments_to_jupyterlab(dev, monkeypatch):
    skip_student_generation(dev, monkeypatch)
    assert dev.main(["lab", "--no-browser", "--port", "8899", "--ServerApp.token=x"]) == 0
    (cmd,) = dev.rec.jupyter_calls()
    i = cmd.index("--no-browser")
    assert cmd[i:i + 4] == ["--no-browser", "--port", "8899", "--ServerApp.token=x"]
    assert "--solutions" not in cmd and "--reinstall" not in cmd


def test_lab_sets_the_simulated_rig_by_default(dev, monkeypatch):
    skip_student_generation(dev, monkeypatch)
    envs = []
    monkeypatch.setattr(dev, "run", lambda *cmd, **kw: envs.append(kw.get("env")) or 0)
    monkeypatch.delenv("BBLAB_PORT", raising=False)
    dev.main(["lab"])
    assert envs[-1]["BBLAB_PORT"] == "sim"
    monkeypatch.setenv("BBLAB_PORT", "/dev/ttyACM0")
    dev.main(["lab"])
    assert envs[-1]["BBLAB_PORT"] == "/dev/ttyACM0"


def test_test_passes_arguments_to_the_unit_run_only(dev, monkeypatch):
    (dev.ROOT / "notebooks" / "00-a.ipynb").rename(dev.ROOT / "notebooks" / "00-x.ipynb")
    assert dev.main(["test", "tests/test_dev.py", "-x"]) == 0
    pytest_runs = [c[3:] for c in dev.rec.calls if c[1:3] == ["-m", "pytest"]]
    assert pytest_runs[0] == ["tests/test_dev.py", "-x"]
    assert len(pytest_runs) == 3 and all("--nbval" in r for r in pytest_runs[1:])


def test_test_without_arguments_runs_as_before(dev):
    assert dev.main(["test"]) == 0
    cmds = [c[1:] for c in dev.rec.calls if c[1:3] != ["-m", "pip"] and c[1] != "-c"]
    nbval = ["-m", "pytest", "--nbval", "--nbval-current-env", "-p", "no:cacheprovider",
             "--nbval-cell-timeout=300", "notebooks"]
    assert cmds == [["-m", "ruff", "check", "."],
                    ["-m", "pytest", "tests", "bblab", "--doctest-modules"],
                    nbval, nbval]
    assert dev.rec.pip_calls()[-1][-2:] == ["-e", ".[test]"]


def test_usage_errors(dev, capsys):
    assert dev.main([]) == 2
    assert dev.main(["serve"]) == 2
    assert dev.main(["lab", "--help"]) == 0
    assert "--solutions" in capsys.readouterr().out
    assert dev.rec.calls == []


# --- 2. root ----------------------------------------------------------------------------------

@pytest.mark.skipif(sys.platform == "win32", reason="no os.geteuid on Windows")
def test_root_adds_allow_root_once(dev, monkeypatch, capsys):
    skip_student_generation(dev, monkeypatch)
    monkeypatch.setattr(dev, "is_root", load_dev().is_root)   # the real check, on geteuid
    monkeypatch.setattr(dev.os, "geteuid", lambda: 0)
    dev.main(["lab", "--no-browser"])
    assert "adding --allow-root" in capsys.readouterr().out
    dev.main(["lab", "--allow-root", "--no-browser"])
    assert "adding --allow-root" not in capsys.readouterr().out
    first, second = dev.rec.jupyter_calls()
    assert first.count("--allow-root") == 1 and "--no-browser" in first
    assert second.count("--allow-root") == 1

    monkeypatch.setattr(dev.os, "geteuid", lambda: 1000)
    dev.main(["lab"])
    assert "--allow-root" not in dev.rec.jupyter_calls()[-1]


def test_no_geteuid_means_not_root(dev, monkeypatch):
    monkeypatch.delattr(dev.os, "geteuid", raising=False)
    assert load_dev().is_root() is False


# --- 3. install only when needed --------------------------------------------------------------

def test_second_setup_does_not_call_pip_until_pyproject_changes(dev):
    dev.setup("lab")
    assert dev.venvs_created == 1
    assert [c[-2:] for c in dev.rec.pip_calls()] == [["--upgrade", "pip"], ["-e", ".[lab]"]]
    stamp = dev.VENV / ".bblab-install-lab"
    assert stamp.read_text().split()[0] == dev.hashlib.sha256(
        (dev.ROOT / "pyproject.toml").read_bytes()).hexdigest()

    dev.rec.calls.clear()
    dev.setup("lab")                       # offline relaunch: no pip at all
    assert dev.rec.calls == [] and dev.venvs_created == 1

    dev.setup("test")                      # another extra has its own stamp
    assert dev.rec.pip_calls()[-1][-2:] == ["-e", ".[test]"]

    dev.rec.calls.clear()
    with open(dev.ROOT / "pyproject.toml", "a") as f:
        f.write('version = "0.2.0"\n')
    dev.setup("lab")
    assert dev.rec.pip_calls()[-1][-2:] == ["-e", ".[lab]"]
    dev.rec.calls.clear()
    dev.setup("lab")
    assert dev.rec.calls == []


def test_kernel_is_compiled_after_an_install_only(dev, monkeypatch, capsys):
    """After pip (lab and test setups, and --reinstall) the simulation kernel is compiled
    into numba's cache, so the first notebook run does not compile; a relaunch does not."""
    for extra in ("lab", "test"):
        dev.rec.calls.clear()
        dev.setup(extra)
        pips, warms = dev.rec.pip_calls(), dev.rec.warm_calls()
        assert len(warms) == 1 and "import bblab.simulate.kernel" in warms[0][2]
        assert dev.rec.calls.index(warms[0]) > dev.rec.calls.index(pips[-1])   # after pip
        assert warms[0][0] == str(dev.venv_python())                           # in the venv
        dev.rec.calls.clear()
        dev.setup(extra)                   # nothing installed: nothing compiled
        assert dev.rec.calls == []
    dev.setup("lab", reinstall=True)
    assert len(dev.rec.warm_calls()) == 1
    # a kernel that does not compile only warns (the numpy engine still works)
    monkeypatch.setattr(dev, "run", lambda *cmd, **kw: 1 if cmd[1] == "-c" else 0)
    dev.setup("lab", reinstall=True)
    assert (dev.VENV / ".bblab-install-lab").exists()
    assert "did not compile" in capsys.readouterr().err


def test_warm_code_runs():
    """The command dev.py runs after an install works on this checkout."""
    import subprocess

    dev = load_dev()
    out = subprocess.run([sys.executable, "-c", dev.WARM_CODE], cwd=REPO, capture_output=True,
                         text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() in ("simulation kernel ready",
                                  "numba not available: simulations run on numpy")


def test_reinstall_forces_pip(dev):
    dev.setup("lab")
    dev.rec.calls.clear()
    dev.main(["lab", "--reinstall", "--solutions"])
    assert dev.rec.pip_calls()[-1][-2:] == ["-e", ".[lab]"]
    assert "--reinstall" not in dev.rec.jupyter_calls()[-1]


def test_failed_install_leaves_no_stamp(dev, monkeypatch):
    dev.setup("lab")
    with open(dev.ROOT / "pyproject.toml", "a") as f:
        f.write("# changed\n")
    monkeypatch.setattr(dev, "run", lambda *cmd, **kw: 1)       # e.g. no network
    with pytest.raises(SystemExit):
        dev.setup("lab")
    assert not (dev.VENV / ".bblab-install-lab").exists()
    assert dev.install_needed("lab") is not None


def test_new_venv_installs_even_with_a_stale_stamp(dev):
    dev.setup("lab")
    dev.venv_python().unlink()             # a broken environment left at the same path
    dev.rec.calls.clear()
    dev.setup("lab")
    assert dev.venvs_created == 2 and dev.rec.pip_calls()


def test_moved_checkout_reinstalls(dev, monkeypatch, tmp_path):
    dev.setup("lab")
    moved = tmp_path / "moved"
    shutil.copytree(dev.ROOT, moved)
    monkeypatch.setattr(dev, "ROOT", moved)
    monkeypatch.setattr(dev, "VENV", moved / ".venv")
    assert dev.install_needed("lab") is not None   # the editable install points at the old path


# --- 5. student versions ----------------------------------------------------------------------

def test_default_opens_student_and_solutions_opens_notebooks(dev, monkeypatch, capsys):
    seen = []
    monkeypatch.setattr(dev, "ensure_student_versions", lambda py: seen.append(py) or ([], []))
    dev.main(["lab"])
    assert "student versions in student/" in capsys.readouterr().out
    dev.main(["lab", "--solutions"])
    assert "reference solutions in notebooks/" in capsys.readouterr().out
    student, solutions = dev.rec.jupyter_calls()
    assert student[student.index("--notebook-dir") + 1] == str(dev.ROOT / "student")
    assert solutions[solutions.index("--notebook-dir") + 1] == str(dev.ROOT / "notebooks")
    assert "--solutions" not in solutions
    assert len(seen) == 1                  # --solutions generates nothing


def test_student_generation_copies_only_missing_notebooks(dev, monkeypatch, capsys):
    def fake_student_version(*cmd, **kw):
        args = [str(c) for c in cmd]
        out = Path(args[args.index("--out") + 1])
        for p in Path(args[args.index("student-version") + 1]).glob("*.ipynb"):
            (out / p.name).write_text("generated " + p.name)
        return 0

    monkeypatch.setattr(dev, "run", fake_student_version)
    student = dev.ROOT / "student"
    student.mkdir()
    (student / "00-a.ipynb").write_bytes(b"my edits\r\n")
    generated, kept = dev.ensure_student_versions("py")
    assert generated == ["01-b.ipynb"] and kept == ["00-a.ipynb"]
    assert (student / "00-a.ipynb").read_bytes() == b"my edits\r\n"
    assert (student / "01-b.ipynb").read_text() == "generated 01-b.ipynb"
    out = capsys.readouterr().out
    assert "generated in student/: 01-b.ipynb" in out and "kept" in out and "00-a.ipynb" in out

    monkeypatch.setattr(dev, "run", lambda *a, **k: pytest.fail("nothing is missing"))
    assert dev.ensure_student_versions("py") == ([], ["00-a.ipynb", "01-b.ipynb"])


def test_student_generation_failure_exits(dev, monkeypatch):
    monkeypatch.setattr(dev, "run", lambda *a, **k: 2)
    with pytest.raises(SystemExit):
        dev.ensure_student_versions("py")
    assert not (dev.ROOT / "student" / "00-a.ipynb").exists()


def test_real_student_version_keeps_an_edited_notebook(tmp_path, monkeypatch):
    """The real `bblab student-version`, on two of the course notebooks."""
    dev = load_dev()
    root = tmp_path / "repo"
    (root / "notebooks").mkdir(parents=True)
    for name in ("00-start-here.ipynb", "05-pole-placement.ipynb"):
        shutil.copy(REPO / "notebooks" / name, root / "notebooks" / name)
    student = root / "student"
    student.mkdir()
    edited = b'{"cells": [], "metadata": {}, "nbformat": 4, "nbformat_minor": 5, "mine": 1}\n'
    (student / "00-start-here.ipynb").write_bytes(edited)
    monkeypatch.setattr(dev, "ROOT", root)
    monkeypatch.setenv("PYTHONPATH", str(REPO))   # this checkout's bblab
    generated, kept = dev.ensure_student_versions(sys.executable)
    assert generated == ["05-pole-placement.ipynb"] and kept == ["00-start-here.ipynb"]
    assert (student / "00-start-here.ipynb").read_bytes() == edited
    assert sorted(p.name for p in student.iterdir()) == ["00-start-here.ipynb",
                                                         "05-pole-placement.ipynb"]
    text = (student / "05-pole-placement.ipynb").read_text(encoding="utf-8")
    assert "# EXERCISE" in text
    assert '"outputs": []' in text and '"output_type"' not in text


def test_notebooks_need_no_file_beside_them():
    """student/ receives notebooks only: no notebook may refer to a file next to it."""
    for path in sorted((REPO / "notebooks").glob("*.ipynb")):
        for cell in json.loads(path.read_text(encoding="utf-8"))["cells"]:
            assert not cell.get("attachments"), path.name
            if cell["cell_type"] != "markdown":
                continue
            src = "".join(cell["source"])
            for target in re.findall(r"\]\(([^)\s]+)|src=[\"']([^\"']+)", src):
                link = target[0] or target[1]
                assert re.match(r"(https?:|#|[0-9][0-9]-[\w-]+\.ipynb)", link), (path.name, link)


# --- 4. packaging -----------------------------------------------------------------------------

def test_license_is_an_spdx_string():
    data = tomllib.loads((REPO / "pyproject.toml").read_text())
    assert data["project"]["license"] == "MIT"
    setuptools = [r for r in data["build-system"]["requires"] if r.startswith("setuptools")]
    assert setuptools == ["setuptools>=77"]     # SPDX license strings need setuptools 77


def test_dev_py_is_stdlib_only():
    tree = (REPO / "tools" / "dev.py").read_text()
    imports = set(re.findall(r"^(?:from|import) (\w+)", tree, re.M))
    assert imports <= set(sys.stdlib_module_names) | {"__future__"}, imports
