// protocol.h - constants of wire protocol v1.2 (firmware/PROTOCOL.md is the definition).
//
// Plain C++11, no Arduino headers: this file, like every header of the core, compiles on the
// host (tests/firmware/) and on the AVR. Remember: on the AVR `int` is 16 bits and `double`
// is a 32-bit float, so the core uses fixed-width integers and `float` only.
#ifndef BBLAB_PROTOCOL_H
#define BBLAB_PROTOCOL_H

#include <stdint.h>

namespace bbrig {

#define BBLAB_PROTO_VERSION_STR "1"
#define BBLAB_PROTO_MINOR_STR "2"
#define BBLAB_FW_VERSION_STR "1.1.0"

// "READY proto=1 fw=1.1.0 minor=2" and "VER proto=1 fw=1.1.0 minor=2" share this tail. The
// wire's proto= is the major version; minor= (v1.2) tells a host which commands it may use.
static const char kVersionTail[] = " proto=" BBLAB_PROTO_VERSION_STR " fw=" BBLAB_FW_VERSION_STR
                                   " minor=" BBLAB_PROTO_MINOR_STR;

const uint8_t kMaxLine = 40;        // host -> rig line, characters, terminator excluded
const uint8_t kFrameLen = 54;       // telemetry frame, bytes, '\n' included
const uint8_t kMaxReply = 72;       // longest reply line (STAT with four 10-digit counters) + '\n'
const uint32_t kPeriodUs = 10000;   // control period, µs (100 Hz)
const float kPeriodHz = 100.0f;     // 1 / T
const float kPeriodS = 0.01f;       // T, s
const uint16_t kEchoMinUs = 115;    // shortest valid PING echo, µs (round trip)

// Command / reply error codes.
enum ErrCode : uint8_t {
  kOk = 0,
  kErrUnknown = 1,   // "unknown command"
  kErrBadArg = 2,    // "bad argument"
  kErrRange = 3,     // "out of range"
  kErrTooLong = 4,   // "line too long"
  kErrState = 5      // "not idle" / "mode idle" / "armed"
};

// Modes.
enum Mode : uint8_t { kModeIdle = 0, kModeClosedLoop = 1, kModeOpenLoop = 2 };

// State estimators (v1.2 EST): filtered differences (the v1.0 loop) or the observer.
enum Est : uint8_t { kEstFd = 0, kEstObs = 1 };

// Status flags (frame byte `flags`).
const uint8_t kFlagWdg = 1u << 0;     // watchdog trip (latched)
const uint8_t kFlagBall = 1u << 1;    // ball lost (latched)
const uint8_t kFlagAngle = 1u << 2;   // |theta| over the limit (latched)
const uint8_t kFlagVlim = 1u << 3;    // |u| over the voltage limit (latched)
const uint8_t kFlagOvr = 1u << 4;     // overrun in or since the previous frame
const uint8_t kFlagArmed = 1u << 5;   // motor driven
const uint8_t kFlagCl = 1u << 6;      // mode closed loop
const uint8_t kFlagOl = 1u << 7;      // mode open loop
const uint8_t kFaultMask = kFlagWdg | kFlagBall | kFlagAngle | kFlagVlim;

}  // namespace bbrig

#endif  // BBLAB_PROTOCOL_H
