"""pyproject.toml and environment.yml must list the same packages."""
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    tomllib = pytest.importorskip("tomli")

CONDA_NAMES = {"pyserial": "pyserial"}   # pip name -> conda-forge name where they differ


def _name_spec(req):
    m = re.match(r"\s*([A-Za-z0-9_.\-]+)\s*(.*)", req)
    return m.group(1).lower(), m.group(2).split(";")[0].replace(" ", "")


def pyproject_requirements():
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())
    proj = data["project"]
    reqs = list(proj["dependencies"])
    for extra in ("lab", "grade", "test"):
        reqs += proj["optional-dependencies"][extra]
    return dict(_name_spec(r) for r in reqs if "python_version" not in r)


def environment_requirements():
    out, in_pip, in_deps = {}, False, False
    for line in (ROOT / "environment.yml").read_text().splitlines():
        s = line.split("#")[0].rstrip()
        if not s.strip():
            continue
        if not s.startswith(" "):
            in_deps = s.startswith("dependencies:")
            continue
        if not in_deps:
            continue
        if s.strip() == "- pip:":
            in_pip = True
            continue
        m = re.match(r"\s*-\s+(.+)", s)
        if m and not in_pip:
            name, spec = _name_spec(m.group(1))
            if name not in ("python", "pip"):
                out[name] = spec
    return out


def test_same_packages_and_versions():
    py = {CONDA_NAMES.get(k, k): v for k, v in pyproject_requirements().items()}
    env = environment_requirements()
    assert sorted(py) == sorted(env), (
        f"only in pyproject: {sorted(set(py) - set(env))}; only in environment.yml: {sorted(set(env) - set(py))}")
    for name in py:
        assert py[name] == env[name], f"{name}: pyproject {py[name]!r} vs environment.yml {env[name]!r}"


def test_environment_ends_with_editable_install():
    text = (ROOT / "environment.yml").read_text()
    assert "conda-forge" in text and "python=3.11" in text
    assert re.search(r"- pip:\s*\n\s*- -e \.\s*$", text)


def test_runtime_dependencies_are_the_issue_list():
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())
    names = {_name_spec(r)[0] for r in data["project"]["dependencies"]}
    # issue 12 added numba: the compiled simulation kernel (bblab/simulate/kernel.py) makes one
    # nonlinear run ~10x faster than solve_ivp and a batch near the machine's limit; without it
    # (a platform numba does not support yet) the numpy engine runs, so it is never required.
    # It also added threadpoolctl (pure Python): design.placement.single_threaded keeps the
    # 4x4/5x5 linear algebra off BLAS threads, which cost the tuning slider 10-40 ms a move.
    assert names == {"control", "numpy", "scipy", "sympy", "matplotlib", "ipywidgets", "nbval",
                     "pyserial", "numba", "threadpoolctl"}
