"""The reference sketch builds for the Uno with avr-g++ and Debian's Arduino core, in budget.

Needs ``gcc-avr avr-libc arduino-core-avr`` and ``make``; skipped with the reason otherwise.
Builds into a temporary folder via ``firmware/Makefile``; checks the size line the Makefile
prints against avr-size's own section table, and that the budget check can fail.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FIRMWARE = ROOT / "firmware"
ARDUINO_CORE = Path("/usr/share/arduino/hardware/arduino/avr/cores/arduino")
UNO_FLASH, UNO_RAM = 32256, 2048  # 32 KiB minus the 512 B bootloader; 2 KiB SRAM

MISSING = [
    tool
    for tool in ("make", "avr-g++", "avr-gcc", "avr-size", "avr-objcopy")
    if shutil.which(tool) is None
]
if not (ARDUINO_CORE / "Arduino.h").exists():
    MISSING.append(f"Arduino core ({ARDUINO_CORE}; apt install arduino-core-avr)")

pytestmark = [
    pytest.mark.toolchain,
    pytest.mark.skipif(
        bool(MISSING),
        reason=f"AVR toolchain missing: {', '.join(MISSING)} "
        "(apt install make gcc-avr avr-libc binutils-avr arduino-core-avr)",
    ),
]

SIZE_LINE = re.compile(
    r"bblab_rig: flash (\d+) B of 32256 B \(([\d.]+) %\), "
    r"RAM (\d+) B of 2048 B \(([\d.]+) %\), budget 75 %"
)


def make(build: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        ["make", "-C", str(FIRMWARE), f"BUILD={build}", *args],
        check=False,
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.fixture(scope="module")
def build(tmp_path_factory):
    out = tmp_path_factory.mktemp("avr")
    res = make(out)
    assert res.returncode == 0, res.stdout + res.stderr
    return out, res.stdout


def section_sizes(elf: Path) -> dict[str, int]:
    table = subprocess.run(
        ["avr-size", "-A", str(elf)], capture_output=True, text=True, check=True
    ).stdout
    return {m[1]: int(m[2]) for m in re.finditer(r"^(\.\w+)\s+(\d+)\s+\d+$", table, re.MULTILINE)}


def test_sketch_builds_to_elf_and_hex(build):
    out, _ = build
    assert (out / "bblab_rig.elf").stat().st_size > 0
    hex_lines = (out / "bblab_rig.hex").read_text().splitlines()
    assert hex_lines[0].startswith(":") and hex_lines[-1] == ":00000001FF"  # Intel HEX EOF


def test_size_is_reported_and_within_75_percent(build):
    out, log = build
    m = SIZE_LINE.search(log)
    assert m, log
    flash, flash_pct, ram, ram_pct = int(m[1]), float(m[2]), int(m[3]), float(m[4])
    sec = section_sizes(out / "bblab_rig.elf")
    assert flash == sec[".text"] + sec[".data"]
    assert ram == sec[".data"] + sec[".bss"]
    assert flash_pct == pytest.approx(100 * flash / UNO_FLASH, abs=0.05)
    assert ram_pct == pytest.approx(100 * ram / UNO_RAM, abs=0.05)
    assert flash <= 0.75 * UNO_FLASH and ram <= 0.75 * UNO_RAM


def test_budget_check_fails_when_exceeded(build):
    out, _ = build
    res = make(out, "size", "BUDGET_PCT=10")
    assert res.returncode != 0
    assert "FAIL: over budget" in res.stdout


def test_firmware_reports_the_protocol_versions(build):
    out, _ = build
    vectors = json.loads((FIRMWARE / "test_vectors.json").read_text(encoding="utf-8"))
    tail = f" proto={vectors['protocol']} fw={vectors['firmware']}".encode()
    assert tail in (out / "bblab_rig.elf").read_bytes()  # READY / VER text in .data


def test_ardumoto_pinout_builds(tmp_path):
    res = make(tmp_path, "EXTRA_FLAGS=-DBBLAB_SHIELD=BBLAB_SHIELD_ARDUMOTO")
    assert res.returncode == 0, res.stdout + res.stderr
    assert SIZE_LINE.search(res.stdout), res.stdout
