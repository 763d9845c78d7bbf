# rig/protocol.py - wire protocol v1.2 in Python: one import for its link, frames, commands, replies
"""The rig wire protocol, version 1.2, in Python: the one Python definition.

``firmware/PROTOCOL.md`` defines the protocol; this package of modules implements it for
the host client (:mod:`bblab.rig.client`), the firmware port (:mod:`bblab.rig.firmware`)
and the simulated rig (:mod:`bblab.rig.simrig`), and ``tests/test_protocol.py`` checks
it against the shared ``firmware/test_vectors.json``. This module gathers it under one
name (``from bblab.rig import protocol as P``); each part lives in its own module:

* :mod:`bblab.rig.link`: versions, serial speed, loop period, line and frame sizes.
* :mod:`bblab.rig.frame`: telemetry, :class:`Frame` (:meth:`Frame.encode`,
  :meth:`Frame.decode` raising :class:`FrameError` with a ``reason``, :meth:`Frame.si`),
  :func:`crc8`, :class:`Flag`.
* :mod:`bblab.rig.commands`: :func:`parse_command` (the rig side's grammar and ranges,
  raising :class:`CommandError` with the reply code).
* :mod:`bblab.rig.command_lines`: :func:`format_number` and the line builders
  :func:`gains_line`, :func:`nbar_line` …, v1.2 :func:`ki_line`, :func:`est_line`,
  :func:`int_line`, :func:`observer_lines` (the host side).
* :mod:`bblab.rig.replies`: :func:`version_line`, :func:`parse_reply`,
  :func:`parse_version`, :func:`parse_hello` (the v1.1 ``sim=`` and v1.2 ``minor=``
  fields), :func:`tag_simulated`, :func:`parse_stat`, :func:`parse_control` (v1.2 ``CTRL``).
* :mod:`bblab.rig.conversions`: :func:`adc_to_angle`, :func:`echo_to_position`,
  :func:`position_to_echo`, :func:`echo_valid`, :func:`pwm_duty`.

Examples
--------
>>> from bblab.rig import protocol as P
>>> P.Frame.decode(P.Frame(1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 750, 0).encode()).u
750
"""

from __future__ import annotations

from .command_lines import (
    cal_line,
    est_line,
    filt_line,
    format_number,
    gains_line,
    int_line,
    ki_line,
    lim_line,
    mode_line,
    nbar_line,
    obs_line,
    observer_lines,
    ref_line,
    tel_line,
    volt_line,
)
from .commands import (
    DEFAULTS,
    ERR_TEXT,
    ESTIMATORS,
    INTEGER_KEYS,
    MODES,
    OBSERVER_SHAPES,
    RANGES,
    V12_KEYS,
    Command,
    CommandError,
    ErrorCode,
    parse_command,
    parse_number,
)
from .conversions import (
    ADC_MAX,
    ECHO_MIN_US,
    PWM_PER_VOLT,
    SPEED_OF_SOUND_MM_PER_US,
    TILT_MV_PER_G,
    VREF_MV,
    adc_to_angle,
    echo_to_position,
    echo_valid,
    position_to_echo,
    pwm_duty,
)
from .frame import FAULT_FLAGS, SCALES, Flag, Frame, FrameError, crc8, flag_names
from .link import (
    BANDWIDTH_FRACTION,
    BAUDRATE,
    BYTES_PER_S,
    FIRMWARE_VERSION,
    FRAME_LEN,
    MAX_LINE,
    PERIOD_S,
    PERIOD_US,
    PROTOCOL_MINOR,
    PROTOCOL_VERSION,
    RATE_HZ,
    READY_TIMEOUT_S,
)
from .replies import (
    SIM_KINDS,
    Control,
    Hello,
    Reply,
    parse_control,
    parse_hello,
    parse_reply,
    parse_stat,
    parse_version,
    tag_simulated,
    version_line,
)

__all__ = [
    "ADC_MAX",
    "BANDWIDTH_FRACTION",
    "BAUDRATE",
    "BYTES_PER_S",
    "DEFAULTS",
    "ECHO_MIN_US",
    "ERR_TEXT",
    "FAULT_FLAGS",
    "ESTIMATORS",
    "FIRMWARE_VERSION",
    "FRAME_LEN",
    "INTEGER_KEYS",
    "MAX_LINE",
    "MODES",
    "OBSERVER_SHAPES",
    "PERIOD_S",
    "PERIOD_US",
    "PROTOCOL_MINOR",
    "PROTOCOL_VERSION",
    "PWM_PER_VOLT",
    "RANGES",
    "RATE_HZ",
    "SCALES",
    "READY_TIMEOUT_S",
    "SIM_KINDS",
    "SPEED_OF_SOUND_MM_PER_US",
    "TILT_MV_PER_G",
    "V12_KEYS",
    "VREF_MV",
    "Command",
    "CommandError",
    "Control",
    "ErrorCode",
    "Flag",
    "Frame",
    "FrameError",
    "Hello",
    "Reply",
    "adc_to_angle",
    "cal_line",
    "crc8",
    "echo_to_position",
    "echo_valid",
    "est_line",
    "filt_line",
    "flag_names",
    "format_number",
    "gains_line",
    "int_line",
    "ki_line",
    "lim_line",
    "mode_line",
    "nbar_line",
    "obs_line",
    "observer_lines",
    "parse_command",
    "parse_control",
    "parse_hello",
    "parse_number",
    "parse_reply",
    "parse_stat",
    "parse_version",
    "position_to_echo",
    "pwm_duty",
    "ref_line",
    "tag_simulated",
    "tel_line",
    "version_line",
    "volt_line",
]
