"""Bad input to the ``bblab`` command gets exit code 2 and one clear line, never a traceback.

Each test pins a fact that holds independently of the code: what the user typed must be
named in the message, the OS's own reason for a failed file operation (``os.strerror``),
a pole at +5 is unstable by definition, JSON has no NaN or Infinity, and so on.
"""

import errno
import json
import os
import subprocess
import sys

import pytest

from bblab.cli import main

GOOD = {
    "gravity": 9.8,
    "spool": {"mass": 0.0094, "inertia": 9.06e-6, "rolling_radius": 0.0146},
    "motor": {"torque_constant": 0.0332, "resistance": 25.0, "system_inertia": 3.7994e-7},
}


def fails(capsys, *argv):
    """Run ``bblab argv``; assert exit 2, nothing on stdout, no traceback; return stderr."""
    rc = main([str(a) for a in argv])
    cap = capsys.readouterr()
    assert rc == 2, (rc, cap.out, cap.err)
    assert "Traceback" not in cap.err
    assert cap.out == ""
    return cap.err


def strict_json(text):
    """json.loads that refuses NaN and Infinity, which JSON (RFC 8259) does not have."""

    def refuse(name):
        raise AssertionError(f"{name} is not JSON")

    return json.loads(text, parse_constant=refuse)


def params_file(tmp_path, text, name="p.json"):
    f = tmp_path / name
    f.write_text(text if isinstance(text, str) else json.dumps(text))
    return f


# --- bblab model --params ------------------------------------------------------------------


def test_params_path_that_is_a_directory(tmp_path):
    # a real process: the message is the whole of stderr, and there is no traceback
    p = subprocess.run(
        [sys.executable, "-m", "bblab", "model", "--params", str(tmp_path), "--json"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 2
    assert p.stdout == "" and "Traceback" not in p.stderr
    assert str(tmp_path) in p.stderr
    assert os.strerror(errno.EISDIR) in p.stderr  # the OS's own reason
    assert "allowed" in p.stderr


@pytest.mark.parametrize(
    "section, value, shown",
    [
        ("datasheet", [1, 2], "datasheet = [1, 2] is a JSON array"),
        ("geometry", "big", "geometry = 'big' is a JSON string"),
        ("spool", [0.0094, 9.06e-6, 0.0146], "spool = [0.0094, 9.06e-06, 0.0146] is a JSON array"),
        ("motor", 25, "motor = 25 is a JSON number"),
        ("name", ["x"], "name = ['x'] is a JSON array"),
        ("description", 3, "description = 3 is a JSON number"),
        ("gravity", "9.8", "gravity = '9.8' is not a number"),
        ("gravity", None, "gravity = None is not a number"),
        ("gravity", True, "gravity = True is not a number"),
    ],
)
def test_params_section_or_field_of_the_wrong_type(capsys, tmp_path, section, value, shown):
    body = dict(GOOD, **{section: value})
    err = fails(capsys, "model", "--params", params_file(tmp_path, body), "--json")
    assert shown in err
    assert "allowed" in err


@pytest.mark.parametrize(
    "entry, shown",
    [
        ({"torque_constant_oz_in_per_A": "4.7"}, "datasheet.torque_constant_oz_in_per_A = '4.7'"),
        ({"rated_voltage_V": {"value": 12, "unit": 12}}, "datasheet.rated_voltage_V.unit = 12"),
        ({"rated_voltage_V": {"unit": "V"}}, "datasheet.rated_voltage_V: an object entry needs"),
        ({"rated_voltage_V": -12}, "datasheet.rated_voltage_V = -12 is out of range"),
    ],
)
def test_params_datasheet_entries_are_checked(capsys, tmp_path, entry, shown):
    err = fails(
        capsys, "model", "--params", params_file(tmp_path, dict(GOOD, datasheet=entry)), "--json"
    )
    assert shown in err and "allowed" in err


def test_params_integer_beyond_the_float_range(capsys, tmp_path):
    # 10**400 is a valid JSON integer but no IEEE double can hold it
    text = json.dumps(GOOD).replace("0.0094", "1" + "0" * 400)
    err = fails(capsys, "model", "--params", params_file(tmp_path, text), "--json")
    assert "spool.mass" in err and "401-digit integer" in err and "out of range" in err
    assert "finite" in err
    # 1e400 parses as inf in Python's json
    text = json.dumps(GOOD).replace("0.0094", "1e400")
    err = fails(capsys, "model", "--params", params_file(tmp_path, text), "--json")
    assert "spool.mass = inf is out of range; allowed: finite and > 0 (kg)" in err


def test_params_whose_model_overflows_are_refused_not_printed_as_infinity(capsys, tmp_path):
    # every field is a finite positive double, but the rolling gain m*g/(m + J/l^2) overflows:
    # m*g = 9.8e308 is beyond the largest double, 1.8e308
    body = json.loads(json.dumps(GOOD))
    body["spool"]["mass"] = 1e308
    err = fails(capsys, "model", "--params", params_file(tmp_path, body), "--json")
    assert "A[1][2] = inf is not finite" in err
    assert "allowed" in err


def test_model_json_is_strict(capsys):
    assert main(["model", "--json"]) == 0
    doc = strict_json(capsys.readouterr().out)
    assert doc["A"][0][1] == 1.0  # x' = x_dot, by definition of the state


def test_unknown_variant_and_non_numeric_options_exit_2(capsys):
    err = fails(capsys, "model", "--variant", "improved", "--json")
    assert "--variant" in err and "'improved'" in err and "published" in err


# --- bblab design ----------------------------------------------------------------------------


def test_design_right_half_plane_pole_warns_and_prints_no_metrics(capsys):
    # a closed-loop pole at s = +5 is unstable by definition: e^{5t} grows without bound
    assert main(["design", "--poles", "5,-20,-60,-6"]) == 0
    cap = capsys.readouterr()
    lines = cap.err.splitlines()
    assert any(
        ln.startswith("WARNING: the closed loop is unstable") and "5+0j" in ln for ln in lines
    )
    assert "unstable: no step metrics" in cap.out
    assert "ess" not in cap.out and "OS " not in cap.out  # no meaningless numbers

    assert main(["design", "--poles=5,-20,-60,-6", "--json"]) == 0
    cap = capsys.readouterr()
    assert cap.err.startswith("WARNING: the closed loop is unstable")
    d = strict_json(cap.out)
    assert d["stable"] is False and d["step"] is None
    assert [complex(*p) for p in d["unstable_poles"]] == [pytest.approx(5)]


def test_design_poles_on_the_imaginary_axis_are_not_stable(capsys):
    # ±5j: an undamped oscillation, which never settles (not asymptotically stable)
    assert main(["design", "--poles=5j,-5j,-20,-60", "--json"]) == 0
    cap = capsys.readouterr()
    assert cap.err.startswith("WARNING: the closed loop is unstable")
    d = strict_json(cap.out)
    assert d["stable"] is False and d["step"] is None
    assert sorted(round(im, 6) for _, im in d["unstable_poles"]) == [-5, 5]


def test_design_stable_poles_give_no_warning(capsys):
    assert main(["design", "--poles=-6+6j,-6-6j,-20,-60", "--json"]) == 0
    cap = capsys.readouterr()
    assert "WARNING" not in cap.err
    assert strict_json(cap.out)["stable"] is True


@pytest.mark.parametrize(
    "option, value, why",
    [
        ("--step", "1e308", "out of range"),
        ("--step", "0", "out of range"),  # a zero step has no response to measure
        ("--step", "nan", "not finite"),
        ("--step", "-inf", "not finite"),
        ("--step", "five", "not a number"),
        ("--rate", "0", "out of range"),
        ("--rate", "-100", "out of range"),
        ("--rate", "1e-300", "out of range"),
        ("--rate", "1e308", "out of range"),
        ("--rate", "nan", "not finite"),
    ],
)
def test_design_numeric_options_out_of_range(capsys, option, value, why):
    err = fails(capsys, "design", "--poles=-6+6j,-6-6j,-20,-60", f"{option}={value}")
    assert f"argument {option}: '{value}' is {why}; allowed: " in err
    assert "<= x <=" in err  # the range is stated


@pytest.mark.parametrize(
    "poles, needle",
    [
        ("inf,-6,-20,-60", "--poles: 'inf' is not finite"),
        ("nan,-6,-20,-60", "--poles: 'nan' is not finite"),
        ("-1e4,-6,-20,-60", "--poles: '-1e4' is out of range"),
        ("-6,-20,-60", "has 3 values; allowed: exactly 4"),
        ("-6,-20,-60,-1,-2", "has 5 values; allowed: exactly 4"),
        (",", "--poles: ',' gives no poles"),
        ("-6+6j,-6-6j,-20,x", "--poles: 'x' is not a number"),
    ],
)
def test_design_bad_poles(capsys, poles, needle):
    err = fails(capsys, "design", f"--poles={poles}")
    assert needle in err and "allowed" in err


def test_design_help_states_every_range(capsys):
    assert main(["design", "--help"]) == 0
    out = " ".join(capsys.readouterr().out.split())
    assert "-0.5 <= x <= 0.5 (m)" in out  # --step: within the 1 m beam
    assert "0.1 <= x <= 100000 (Hz)" in out  # --rate
    assert "|p| <= 1000 rad/s" in out  # --poles


def test_state_feedback_stability_by_definition():
    from bblab import design, model

    fb = design.place(model.linear(), [5, -6, -20, -60])
    assert not fb.stable and fb.unstable_poles == pytest.approx([5])
    assert design.place(model.linear(), [-6 + 6j, -6 - 6j, -20, -60]).stable


# --- bblab simulate: numbers ---------------------------------------------------------------

NUMERIC_OPTIONS = [
    "--nbar",
    "--rate",
    "--integral",
    "--alpha",
    "--step",
    "--duration",
    "--substep",
    "--saturation",
    "--deadzone",
    "--noise-x",
    "--noise-theta",
    "--coulomb",
    "--static",
    "--backlash-deg",
    "--spread",
]


@pytest.mark.parametrize("option", NUMERIC_OPTIONS)
@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "NaN"])
def test_simulate_refuses_nan_and_infinity_in_every_numeric_option(capsys, option, value):
    err = fails(capsys, "simulate", f"{option}={value}")
    assert f"argument {option}: '{value}' is not finite; allowed: a finite number" in err


@pytest.mark.parametrize("option", NUMERIC_OPTIONS + ["--seed", "--batch", "--tilt-bits"])
def test_simulate_refuses_non_numbers(capsys, option):
    err = fails(capsys, "simulate", f"{option}=fast")
    assert f"argument {option}: 'fast' is not" in err and "allowed" in err


@pytest.mark.parametrize(
    "option, value",
    [
        ("--step", "1e308"),  # far off the 1 m beam
        ("--step", "0.6"),
        ("--rate", "0"),
        ("--rate", "-100"),
        ("--rate", "1e308"),
        ("--duration", "0"),
        ("--duration", "-3"),
        ("--substep", "0"),
        ("--substep", "-1e-3"),
        ("--substep", "1e-12"),  # 1e10 RK4 steps per sample: would run for days
        ("--seed", "-1"),
        ("--batch", "0"),
        ("--batch", "-5"),
        ("--batch", "2.5"),
        ("--tilt-bits", "0"),
        ("--tilt-bits", "64"),
        ("--alpha", "1"),
        ("--alpha", "-0.1"),
        ("--spread", "1"),
        ("--saturation", "0"),
        ("--saturation", "-12"),
        ("--deadzone", "-0.1"),
        ("--noise-x", "-1e-3"),
        ("--backlash-deg", "-1"),
        ("--backlash-deg", "1e308"),
        ("--nbar", "1e308"),
    ],
)
def test_simulate_refuses_values_out_of_range(capsys, option, value):
    err = fails(capsys, "simulate", f"{option}={value}")
    assert f"argument {option}: '{value}' is " in err and "; allowed: " in err


def test_simulate_too_short_a_run(capsys):
    # 1 ms at 100 Hz is less than one sample period: there is no closed loop to simulate
    err = fails(capsys, "simulate", "--duration", "0.001")
    assert "duration_s = 0.001 is out of range" in err and "1/rate_hz = 0.01" in err


@pytest.mark.parametrize(
    "option, value, needle",
    [
        ("--K", "1,2,3", "has 3 values"),
        ("--K", "1,2,3,4,5", "has 5 values"),
        ("--K", "1,2,3,nan", "has nan, which is not finite"),
        ("--K", "1,2,3,inf", "has inf, which is not finite"),
        ("--K", "1e308,0,0,0", "has 1e+308, which is out of range"),
        ("--K", "1,2,x,4", "has 'x', which is not a number"),
        ("--x0", "nan,0,0,0", "has nan, which is not finite"),
        ("--x0", "0.6,0,0,0", "has 0.6, which is out of range"),  # off the beam (half 0.5 m)
        ("--x0", "0,0,0", "has 3 values"),
        ("--poles", "nan,-6,-20,-60", "'nan' is not finite"),
        ("--poles", "-6,-20,-60", "has 3 values; allowed: exactly 4"),
    ],
)
def test_simulate_bad_lists(capsys, option, value, needle):
    err = fails(capsys, "simulate", f"{option}={value}")
    assert option.lstrip("-") in err and needle in err and "allowed" in err


def test_negative_values_may_follow_the_option_after_a_space(capsys):
    # argparse alone takes "-6+6j,..." for an option and says "expected one argument"
    assert main(["simulate", "--poles", "-6+6j,-6-6j,-20,-60", "--step", "-1e-2", "--json"]) == 0
    d = strict_json(capsys.readouterr().out)
    assert d["metrics"]["final_value"] == pytest.approx(-0.01, rel=1e-3)


# --- bblab simulate: options that contradict each other -------------------------------------


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--K", "13.9,3.2,0.64,-0.007", "--poles=-6,-7,-8,-9"], "--K: '13.9,3.2,0.64,-0.007' and"),
        (["--batch", "3", "--csv", "x.csv"], "--csv: 'x.csv' cannot record a --batch run"),
        (["--experiment", "--nonlinear"], "--experiment: with --nonlinear would ignore them"),
        (["--experiment", "--step", "0.1"], "--experiment: with --step would ignore them"),
        (["--experiment", "--duration", "3"], "--experiment: with --duration would ignore"),
        (["--experiment", "--x0", "0,0,0,0"], "--experiment: with --x0 would ignore them"),
    ],
)
def test_simulate_contradicting_options(capsys, tmp_path, argv, needle):
    err = fails(capsys, "simulate", *argv)
    assert needle in err and "allowed" in err
    assert not (tmp_path / "x.csv").exists()


# --- bblab simulate: unstable loops ----------------------------------------------------------


def test_simulate_warns_for_an_unstable_design(capsys):
    assert main(["simulate", "--poles", "5,-6,-20,-60", "--json"]) == 0
    err = capsys.readouterr().err
    assert any(
        ln.startswith("WARNING: the closed loop is unstable") and "5+0j" in ln
        for ln in err.splitlines()
    )


def test_simulate_warns_for_the_unstable_10_hz_loop(capsys):
    # the report (§IV): the design for -6±6j, -20, -60 is unstable sampled at 10 Hz
    assert main(["simulate", "--rate", "10", "--duration", "10", "--json"]) == 0
    cap = capsys.readouterr()
    assert "WARNING: the sampled closed loop is unstable at 10 Hz" in cap.err
    assert strict_json(cap.out)["fell"] is True
    assert main(["simulate", "--rate", "100", "--json"]) == 0
    assert "WARNING" not in capsys.readouterr().err


def test_simulate_refuses_a_run_that_overflows(capsys):
    # this gain's sampled loop has spectral radius 2.37 at 100 Hz, and 2.37**830 > 1e308: the
    # 3000 samples of 30 s without beam ends overflow the largest double
    err = fails(capsys, "simulate", "--K", "100,10,10,0.1", "--no-beam-ends", "--duration", "30")
    assert "the run overflowed" in err and "--no-beam-ends" in err and "allowed" in err


# --- bblab simulate: the memory budget -------------------------------------------------------


def test_simulate_batch_of_a_billion_is_refused_before_allocating(capsys, monkeypatch):
    import time
    import tracemalloc

    monkeypatch.delenv("BBLAB_MEMORY_BUDGET", raising=False)
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        # x and u alone are 1e9 scenarios x 301 samples x 16 B = 4.8 TB, far beyond 2 GiB
        err = fails(capsys, "simulate", "--batch", "1000000000")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert time.perf_counter() - t0 < 30
    assert peak < 200 * 2**20  # nothing of size n was allocated
    assert "the run needs about" in err and "TiB" in err  # the estimate
    assert "memory budget of 2 GiB" in err  # the budget
    assert "--memory-budget" in err and "BBLAB_MEMORY_BUDGET" in err  # how to raise it


def test_simulate_duration_beyond_any_memory(capsys, monkeypatch):
    monkeypatch.delenv("BBLAB_MEMORY_BUDGET", raising=False)
    err = fails(capsys, "simulate", "--duration", "1e308")  # 1e310 samples at 100 Hz
    assert "the run needs unbounded memory" in err and "memory budget of 2 GiB" in err
    err = fails(capsys, "simulate", "--duration", "1e7")  # 1e9 samples: about 150 GiB
    assert "GiB" in err and "memory budget of 2 GiB" in err


def test_memory_budget_option_and_environment(capsys, monkeypatch):
    # 200 scenarios x 301 samples hold at least 200*301*16 B = 963 kB of x and u
    monkeypatch.delenv("BBLAB_MEMORY_BUDGET", raising=False)
    err = fails(capsys, "simulate", "--batch", "200", "--memory-budget", "512K")
    assert "memory budget of 512 KiB" in err
    monkeypatch.setenv("BBLAB_MEMORY_BUDGET", "512K")
    assert "memory budget of 512 KiB" in fails(capsys, "simulate", "--batch", "200")
    assert main(["simulate", "--batch", "200", "--memory-budget", "64MiB"]) == 0  # the option wins
    assert strict_json(capsys.readouterr().out)["n"] == 200
    monkeypatch.setenv("BBLAB_MEMORY_BUDGET", "plenty")
    err = fails(capsys, "simulate", "--batch", "2")
    assert "BBLAB_MEMORY_BUDGET" in err and "'plenty' is not a size" in err
    err = fails(capsys, "simulate", "--memory-budget", "-1G")
    assert "argument --memory-budget: '-1G' is not a size" in err


# --- bblab simulate --csv ----------------------------------------------------------------------


def test_csv_into_a_missing_folder(capsys, tmp_path):
    target = tmp_path / "no" / "such" / "run.csv"
    err = fails(capsys, "simulate", "--csv", target)
    assert f"--csv: '{target}' cannot be written: {os.strerror(errno.ENOENT)}" in err
    assert "allowed" in err and not target.parent.exists()


def test_csv_onto_a_directory(capsys, tmp_path):
    err = fails(capsys, "simulate", "--csv", tmp_path)
    assert str(tmp_path) in err and os.strerror(errno.EISDIR) in err
    assert list(tmp_path.iterdir()) == []  # no temporary file is left behind
    err = fails(capsys, "simulate", "--csv", "/")
    assert "--csv: '/' cannot be written: " + os.strerror(errno.EISDIR) in err


def test_csv_empty_path_is_not_silently_ignored(capsys):
    err = fails(capsys, "simulate", "--csv", "")
    assert "--csv: '' is an empty path; allowed: a file path" in err


def test_csv_on_a_full_disk_leaves_no_partial_file(capsys, tmp_path, monkeypatch):
    import csv

    real_writer = csv.writer

    class FullDisk:
        """A csv writer on a disk that fills up after the header and some rows."""

        def __init__(self, f, *args, **kwargs):
            self.w = real_writer(f, *args, **kwargs)

        def writerow(self, row):
            return self.w.writerow(row)

        def writerows(self, rows):
            rows = list(rows)
            self.w.writerows(rows[: len(rows) // 2])  # part of the data reaches the file
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(csv, "writer", FullDisk)
    fresh, old = tmp_path / "fresh.csv", tmp_path / "old.csv"
    old.write_text("an earlier run\n")
    for target in (fresh, old):
        err = fails(capsys, "simulate", "--csv", target)
        assert f"--csv: '{target}' cannot be written: {os.strerror(errno.ENOSPC)}" in err
    assert not fresh.exists()  # nothing that looks like a complete run
    assert old.read_text() == "an earlier run\n"  # the earlier file is untouched
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.csv"]  # no temporary left


def test_csv_written_whole(capsys, tmp_path):
    from bblab.simulate import SimResult

    target = tmp_path / "run.csv"
    assert main(["simulate", "--csv", str(target), "--json"]) == 0
    d = strict_json(capsys.readouterr().out)
    assert SimResult.from_csv(target).time.size == d["samples"] == 301  # 3 s at 100 Hz, + t = 0
    assert [p.name for p in tmp_path.iterdir()] == ["run.csv"]


@pytest.mark.parametrize("command", [["design", "--poles=-6+6j,-6-6j,-20,-60"], ["simulate"]])
@pytest.mark.parametrize("field, value", [("mass", 1e308), ("system_inertia", 1e-320)])
def test_params_whose_model_overflows_are_refused_by_every_command(
    capsys, tmp_path, command, field, value
):
    # m*g is beyond the largest double (1.8e308), and so is the motor pole Kt^2/(J_sys R)
    # for a subnormal J_sys of 1e-320 kg m^2
    body = json.loads(json.dumps(GOOD))
    body["spool" if field == "mass" else "motor"][field] = value
    err = fails(capsys, *command, "--params", params_file(tmp_path, body))
    assert "is not finite (the parameter set 'p' is out of floating-point range)" in err
    assert "allowed" in err


@pytest.mark.parametrize("field, value", [("integral_gain", float("inf")),
                                          ("integral_gain", float("nan")),
                                          ("saturation_V", float("inf")),
                                          ("saturation_V", float("nan"))])
def test_blocks_refuse_infinite_and_nan_settings_by_name(field, value):
    from bblab.simulate.blocks import Blocks
    with pytest.raises(ValueError, match=rf"^{field} = {value!r} is out of range; allowed: "
                                         r"finite"):
        Blocks(**{field: value})


@pytest.mark.parametrize("field, value", [("integral_gain", float("inf")),
                                          ("v_limit", float("inf"))])
def test_the_discrete_controller_refuses_infinite_settings_by_name(field, value):
    from bblab.simulate.blocks import DiscreteController
    with pytest.raises(ValueError, match=rf"^{field} = inf is out of range; allowed: finite"):
        DiscreteController([13.9, 3.2, 0.64, -0.007], **{field: value})
