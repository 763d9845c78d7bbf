// parser.h - host command lines: line assembly, number syntax, command parsing, reply text
// (PROTOCOL.md "Link", "Commands", "Replies"). No state beyond the line being assembled:
// applying a command, and the refusals that depend on the rig's state, live in rig_core.h.
#ifndef BBLAB_PARSER_H
#define BBLAB_PARSER_H

#include <stdint.h>

#include "protocol.h"

namespace bbrig {

// ---------------------------------------------------------------------------------------
// Line assembly: bytes in, complete lines out. A '\r' right before '\n' is dropped; any
// other byte is part of the line. Lines over kMaxLine characters are reported too long.
class LineReader {
 public:
  LineReader() : len_(0), overflow_(false) {}

  // Feed one byte. Returns true when it ended a line; then line()/length() hold it (valid
  // until the next push) and too_long() says whether it was over kMaxLine characters.
  bool push(uint8_t c) {
    if (c != '\n') {
      if (len_ < kMaxLine + 1) {
        buf_[len_++] = (char)c;   // room for 40 characters plus a '\r'
      } else {
        overflow_ = true;
      }
      return false;
    }
    too_long_ = overflow_;
    line_len_ = len_;
    if (line_len_ > 0 && buf_[line_len_ - 1] == '\r') --line_len_;
    if (line_len_ > kMaxLine) too_long_ = true;
    len_ = 0;
    overflow_ = false;
    return true;
  }

  const char* line() const { return buf_; }
  uint8_t length() const { return line_len_; }
  bool too_long() const { return too_long_; }
  void clear() { len_ = 0; overflow_ = false; }

 private:
  char buf_[kMaxLine + 1];
  uint8_t len_;
  uint8_t line_len_ = 0;
  bool overflow_;
  bool too_long_ = false;
};

// ---------------------------------------------------------------------------------------
// Numbers: exactly [+-]?[0-9]+(\.[0-9]+)? (no exponent). Up to 9 significant digits are
// kept exactly in a uint32 mantissa, the rest only move the decimal exponent; the float is
// mantissa * 10^exp, so host and AVR get the same bits.

inline bool is_digit(char c) { return c >= '0' && c <= '9'; }

inline float pow10_pos(uint8_t e) {   // 10^e for e >= 0, by repeated multiplication
  float r = 1.0f;
  while (e--) r *= 10.0f;
  return r;
}

// Parse s[0..n) as a decimal number into *out. Returns false on a syntax error.
inline bool parse_number(const char* s, uint8_t n, float* out) {
  uint8_t i = 0;
  bool neg = false;
  if (i < n && (s[i] == '+' || s[i] == '-')) {
    neg = (s[i] == '-');
    ++i;
  }
  uint32_t mant = 0;
  uint8_t sig = 0;        // significant digits kept in mant
  int16_t exp10 = 0;      // value = mant * 10^exp10
  uint8_t int_digits = 0;
  for (; i < n && is_digit(s[i]); ++i) {
    ++int_digits;
    uint8_t d = (uint8_t)(s[i] - '0');
    if (sig < 9) {
      mant = mant * 10u + d;
      if (mant != 0) ++sig;
    } else {
      ++exp10;           // dropped integer digit
    }
  }
  if (int_digits == 0) return false;
  if (i < n) {
    if (s[i] != '.') return false;
    ++i;
    uint8_t frac_digits = 0;
    for (; i < n && is_digit(s[i]); ++i) {
      ++frac_digits;
      uint8_t d = (uint8_t)(s[i] - '0');
      if (sig < 9) {
        mant = mant * 10u + d;
        if (mant != 0) ++sig;
        --exp10;
      }
    }
    if (frac_digits == 0 || i < n) return false;
  }
  // A 40-character line keeps exp10 within -38..29, so neither branch can overflow; the
  // clamps only make that explicit.
  float v = (float)mant;
  if (mant != 0) {
    if (exp10 > 0) {
      v *= pow10_pos((uint8_t)(exp10 > 29 ? 29 : exp10));
    } else if (exp10 < 0) {
      v /= pow10_pos((uint8_t)(exp10 < -38 ? 38 : -exp10));
    }
  }
  *out = neg ? -v : v;
  return true;
}

// Parse s[0..n) as an integer [+-]?[0-9]+ into *out, saturating at +-2^31-1 (far out of
// every range, so a huge value is "out of range", not "bad argument").
inline bool parse_int(const char* s, uint8_t n, int32_t* out) {
  uint8_t i = 0;
  bool neg = false;
  if (i < n && (s[i] == '+' || s[i] == '-')) {
    neg = (s[i] == '-');
    ++i;
  }
  if (i >= n) return false;
  int32_t v = 0;
  for (; i < n; ++i) {
    if (!is_digit(s[i])) return false;
    int32_t d = s[i] - '0';
    if (v > (INT32_MAX - d) / 10) {
      v = INT32_MAX;
    } else {
      v = v * 10 + d;
    }
  }
  *out = neg ? -v : v;
  return true;
}

// ---------------------------------------------------------------------------------------
// Commands.

enum CmdId : uint8_t {
  kCmdNone = 0,
  kCmdVer, kCmdK, kCmdNbar, kCmdRef, kCmdMode, kCmdVolt,
  kCmdLimV, kCmdLimTh, kCmdLimWdg, kCmdLimEcho,
  kCmdCalTilt, kCmdCalPing, kCmdFilt, kCmdTel,
  kCmdStart, kCmdStop, kCmdHb, kCmdStat
};

// A parsed command. err != kOk means it is refused with that code (1..4 here; 5 is decided
// by the rig's state). f[] holds float arguments, i the integer one, mode the MODE word.
struct Command {
  uint8_t id;
  uint8_t err;
  float f[4];
  int32_t i;
  uint8_t mode;
};

// A word of the line: pointer and length (bytes may be anything, NUL included).
struct Word {
  const char* p;
  uint8_t n;
};

inline bool word_is(const Word& w, const char* lit) {
  uint8_t k = 0;
  for (; lit[k] != '\0'; ++k) {
    if (k >= w.n || w.p[k] != lit[k]) return false;
  }
  return k == w.n;
}

const uint8_t kMaxWords = 6;   // K + 4 numbers, plus one to detect "too many"

// Split at every ' ' (so empty words appear). Returns the word count, capped at kMaxWords.
inline uint8_t split_words(const char* s, uint8_t n, Word* w) {
  uint8_t count = 0;
  uint8_t start = 0;
  for (uint8_t i = 0; i <= n; ++i) {
    if (i == n || s[i] == ' ') {
      if (count < kMaxWords) {
        w[count].p = s + start;
        w[count].n = (uint8_t)(i - start);
      }
      if (count < kMaxWords) ++count;
      start = (uint8_t)(i + 1);
    }
  }
  return count;
}

namespace detail {

inline uint8_t int_arg(const Word& w, int32_t lo, int32_t hi, int32_t* out) {
  if (!parse_int(w.p, w.n, out)) return kErrBadArg;
  return (*out < lo || *out > hi) ? (uint8_t)kErrRange : (uint8_t)kOk;
}

}  // namespace detail

// Parse one line (terminator removed). Never fails to return: bad lines come back with err.
inline Command parse_command(const char* s, uint8_t n) {
  Command c;
  c.id = kCmdNone;
  c.err = kOk;
  c.f[0] = c.f[1] = c.f[2] = c.f[3] = 0.0f;
  c.i = 0;
  c.mode = kModeIdle;
  Word w[kMaxWords];
  uint8_t nw = split_words(s, n, w);
  const Word& kw = w[0];
  uint8_t nargs = (uint8_t)(nw - 1);

  // Keywords without arguments.
  struct Plain {
    const char* name;
    uint8_t id;
  };
  static const Plain kPlain[] = {{"VER", kCmdVer}, {"START", kCmdStart}, {"STOP", kCmdStop},
                                 {"HB", kCmdHb}, {"STAT", kCmdStat}};
  for (uint8_t k = 0; k < sizeof(kPlain) / sizeof(kPlain[0]); ++k) {
    if (word_is(kw, kPlain[k].name)) {
      c.id = kPlain[k].id;
      if (nargs != 0) c.err = kErrBadArg;
      return c;
    }
  }

  if (word_is(kw, "K")) {
    c.id = kCmdK;
    if (nargs != 4) {
      c.err = kErrBadArg;
      return c;
    }
    for (uint8_t k = 0; k < 4; ++k) {
      if (!parse_number(w[k + 1].p, w[k + 1].n, &c.f[k])) {
        c.err = kErrBadArg;
        return c;
      }
    }
    return c;
  }

  // One-argument keywords.
  if (word_is(kw, "NBAR") || word_is(kw, "REF") || word_is(kw, "VOLT") || word_is(kw, "FILT")) {
    c.id = word_is(kw, "NBAR") ? kCmdNbar
         : word_is(kw, "REF")  ? kCmdRef
         : word_is(kw, "VOLT") ? kCmdVolt
                               : kCmdFilt;
    if (nargs != 1 || !parse_number(w[1].p, w[1].n, &c.f[0])) {
      c.err = kErrBadArg;
      return c;
    }
    float v = c.f[0];
    if (c.id == kCmdRef && !(v >= -0.5f && v <= 0.5f)) c.err = kErrRange;
    if (c.id == kCmdFilt && !(v >= 0.0f && v < 1.0f)) c.err = kErrRange;
    return c;
  }
  if (word_is(kw, "TEL")) {
    c.id = kCmdTel;
    c.err = (nargs != 1) ? (uint8_t)kErrBadArg : detail::int_arg(w[1], 0, 100, &c.i);
    return c;
  }
  if (word_is(kw, "MODE")) {
    c.id = kCmdMode;
    if (nargs != 1) {
      c.err = kErrBadArg;
    } else if (word_is(w[1], "IDLE")) {
      c.mode = kModeIdle;
    } else if (word_is(w[1], "CL")) {
      c.mode = kModeClosedLoop;
    } else if (word_is(w[1], "OL")) {
      c.mode = kModeOpenLoop;
    } else {
      c.err = kErrBadArg;
    }
    return c;
  }

  // Two-word keywords: LIM V|TH|WDG|ECHO x, CAL TILT|PING x.
  bool lim = word_is(kw, "LIM");
  if (lim || word_is(kw, "CAL")) {
    c.id = lim ? kCmdLimV : kCmdCalTilt;   // provisional, refined below
    if (nargs != 2) {
      c.err = kErrBadArg;
      return c;
    }
    const Word& sub = w[1];
    const Word& arg = w[2];
    if (lim && (word_is(sub, "V") || word_is(sub, "TH"))) {
      bool volts = word_is(sub, "V");
      c.id = volts ? kCmdLimV : kCmdLimTh;
      if (!parse_number(arg.p, arg.n, &c.f[0])) {
        c.err = kErrBadArg;
        return c;
      }
      float hi = volts ? 12.0f : 1.5f;
      if (!(c.f[0] > 0.0f && c.f[0] <= hi)) c.err = kErrRange;
      return c;
    }
    if (lim && word_is(sub, "WDG")) {
      c.id = kCmdLimWdg;
      c.err = detail::int_arg(arg, 20, 10000, &c.i);
      return c;
    }
    if (lim && word_is(sub, "ECHO")) {
      c.id = kCmdLimEcho;
      c.err = detail::int_arg(arg, 200, 18500, &c.i);
      return c;
    }
    if (!lim && word_is(sub, "TILT")) {
      c.id = kCmdCalTilt;
      c.err = detail::int_arg(arg, 0, 5000, &c.i);
      return c;
    }
    if (!lim && word_is(sub, "PING")) {
      c.id = kCmdCalPing;
      c.err = detail::int_arg(arg, 20, 3000, &c.i);
      return c;
    }
    c.err = kErrBadArg;
    return c;
  }

  c.err = kErrUnknown;
  return c;
}

// ---------------------------------------------------------------------------------------
// Reply text.

// Append the decimal digits of v at p; returns the new end.
inline char* put_u32(char* p, uint32_t v) {
  char tmp[10];
  uint8_t k = 0;
  do {
    tmp[k++] = (char)('0' + (uint8_t)(v % 10u));
    v /= 10u;
  } while (v != 0);
  while (k > 0) *p++ = tmp[--k];
  return p;
}

inline char* put_str(char* p, const char* s) {
  while (*s) *p++ = *s++;
  return p;
}

// "ERR <code> <text>" for codes 1..4 (code 5 carries its own text).
inline const char* err_text(uint8_t code) {
  switch (code) {
    case kErrUnknown: return "ERR 1 unknown command";
    case kErrBadArg: return "ERR 2 bad argument";
    case kErrRange: return "ERR 3 out of range";
    case kErrTooLong: return "ERR 4 line too long";
    default: return "ERR 5 refused";
  }
}

}  // namespace bbrig

#endif  // BBLAB_PARSER_H
