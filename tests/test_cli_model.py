"""`bblab model` and `bblab diagnose` end to end."""
import json
import subprocess
import sys

import pytest


def bblab(*args):
    return subprocess.run([sys.executable, "-m", "bblab", *args], capture_output=True, text=True, timeout=120)


def test_model_json_reproduces_eq7():
    r = bblab("model", "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert set(d) >= {"A", "B", "C", "D", "states", "tf", "params"}
    assert d["A"][1][2] == pytest.approx(1.7758, rel=1e-3)
    assert d["A"][3][3] == pytest.approx(-116.0426, rel=1e-3)
    assert d["B"][3][0] == pytest.approx(3495.3, rel=1e-3)
    assert d["tf"]["num"][-1] == pytest.approx(6207.0014, rel=1e-3)
    assert d["tf"]["den"] == pytest.approx([1, 116.0426, 0, 0, 0], rel=1e-3)
    assert d["states"] == ["x", "x_dot", "theta", "theta_dot"]
    assert d["params"]["spool"]["inertia"] == pytest.approx(9.06e-6)


def test_model_json_corrected():
    d = json.loads(bblab("model", "--variant", "corrected", "--json").stdout)
    assert d["A"][1][2] == pytest.approx(2.167, abs=1e-3)
    assert d["B"][3][0] == pytest.approx(3495.29 / 187.68, rel=1e-3)


def test_params_file(tmp_path):
    f = tmp_path / "p.json"
    f.write_text(json.dumps({"gravity": 9.81, "spool": {"mass": 0.05, "inertia": 2e-5, "rolling_radius": 0.01},
                             "motor": {"torque_constant": 0.05, "resistance": 10.0, "system_inertia": 1e-6,
                                       "gear_ratio": 50}}))
    d = json.loads(bblab("model", "--params", str(f), "--json").stdout)
    assert d["A"][1][2] == pytest.approx(0.05 * 9.81 / (0.05 + 0.2))
    assert d["B"][3][0] == pytest.approx(5000.0)


@pytest.mark.parametrize("body,needle", [
    ({"gravity": 9.8, "spool": {"mass": -1, "inertia": 9e-6, "rolling_radius": 0.0146},
      "motor": {"torque_constant": 0.0332, "resistance": 25, "system_inertia": 3.8e-7}}, "spool.mass = -1"),
    ({"gravity": 9.8, "colour": 1, "spool": {}, "motor": {}}, "unknown key 'colour'"),
    ({"gravity": 9.8, "spool": {"mass": 1, "inertia": 9e-6, "rolling_radius": 0.0146, "x": 1},
      "motor": {"torque_constant": 0.0332, "resistance": 25, "system_inertia": 3.8e-7}}, "unknown key spool.'x'"),
])
def test_bad_params_exit_2_naming_field(tmp_path, body, needle):
    f = tmp_path / "bad.json"
    f.write_text(json.dumps(body))
    r = bblab("model", "--params", str(f), "--json")
    assert r.returncode == 2
    assert needle in r.stderr


def test_diagnose_lists_every_dependency():
    r = bblab("diagnose", "--json")
    d = json.loads(r.stdout)
    assert set(d["packages"]) == {"control", "numpy", "scipy", "sympy", "matplotlib", "ipywidgets", "nbval",
                                  "pyserial", "numba", "threadpoolctl"}
    assert all(d["packages"].values())


def test_diagnose_with_a_port_that_is_not_there_exits_1_and_names_it(tmp_path):
    missing = str(tmp_path / "no-such-port")
    r = bblab("diagnose", "--port", missing)
    assert r.returncode == 1, r.stdout
    assert f"rig on {missing} has problems" in r.stdout and "environment OK" in r.stdout
    d = json.loads(bblab("diagnose", "--port", missing, "--json").stdout)
    assert d["ok"] is False and d["environment_ok"] is True and d["rig"]["ok"] is False


def test_diagnose_with_the_simulated_rig_exits_0():
    r = bblab("diagnose", "--port", "sim")
    assert r.returncode == 0, r.stdout
    assert "rig OK" in r.stdout and "environment OK" in r.stdout


def test_diagnose_lists_the_runtime_dependencies_of_pyproject():
    import re
    from pathlib import Path

    tomllib = pytest.importorskip("tomllib")
    data = tomllib.loads((Path(__file__).resolve().parent.parent / "pyproject.toml").read_text())
    names = {re.match(r"\s*([A-Za-z0-9_.\-]+)", r).group(1).lower()
             for r in data["project"]["dependencies"]}
    from bblab.cli.diagnostics import DEPENDENCIES

    assert set(DEPENDENCIES) == names
