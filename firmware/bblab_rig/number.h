// number.h - the protocol's numbers: syntax, the 32-bit float the rig keeps, and exact range
// checks on the number as written (PROTOCOL.md "Commands", "Numbers and ranges").
#ifndef BBLAB_NUMBER_H
#define BBLAB_NUMBER_H

#include <stdint.h>

namespace bbrig {

inline bool is_digit(char c) { return c >= '0' && c <= '9'; }

inline float pow10_pos(uint8_t e) {   // 10^e for e >= 0, by repeated multiplication
  float r = 1.0f;
  while (e--) r *= 10.0f;
  return r;
}

// A decimal number as written, [+-]?[0-9]+(\.[0-9]+)?: its first 9 significant digits as
// mant * 10^exp10, whether a nonzero digit after them was cut, and the float the rig keeps
// (mant * 10^exp10 in 32-bit floats, so host and AVR get the same bits).
struct Number {
  float v;         // the value the rig uses
  uint32_t mant;   // first 9 significant digits (< 10^9)
  int8_t exp10;    // value as written = mant * 10^exp10 (+ the cut digits)
  bool neg;        // a '-' sign (also on zero)
  bool cut;        // a nonzero digit beyond the ninth significant one was dropped
};

// Parse s[0..n) into *out. Returns false on a syntax error.
inline bool parse_number(const char* s, uint8_t n, Number* out) {
  uint8_t i = 0;
  bool neg = false;
  if (i < n && (s[i] == '+' || s[i] == '-')) {
    neg = (s[i] == '-');
    ++i;
  }
  uint32_t mant = 0;
  uint8_t sig = 0;        // significant digits kept in mant
  int16_t exp10 = 0;      // value = mant * 10^exp10
  bool cut = false;
  uint8_t int_digits = 0;
  for (; i < n && is_digit(s[i]); ++i) {
    ++int_digits;
    uint8_t d = (uint8_t)(s[i] - '0');
    if (sig < 9) {
      mant = mant * 10u + d;
      if (mant != 0) ++sig;
    } else {
      ++exp10;           // dropped integer digit
      cut = cut || d != 0;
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
      } else {
        cut = cut || d != 0;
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
  out->v = neg ? -v : v;
  out->mant = mant;
  out->exp10 = (int8_t)exp10;
  out->neg = neg;
  out->cut = cut;
  return true;
}

// The float alone (tests, and callers that need no range check).
inline bool parse_number(const char* s, uint8_t n, float* out) {
  Number x;
  if (!parse_number(s, n, &x)) return false;
  *out = x.v;
  return true;
}

// Sign of |x as written| - bm * 10^be (-1, 0, 1), exact: the digits beyond the ninth count.
// The bounds of the protocol have few digits, so a cut digit decides only a tie.
inline int8_t cmp_magnitude(const Number& x, uint32_t bm, int8_t be) {
  uint32_t m = x.mant;
  int8_t e = x.exp10;
  if (m == 0) return bm == 0 ? 0 : -1;   // a cut digit implies m != 0
  if (bm == 0) return 1;
  while (e > be) {
    if (m > 429496729u) return 1;        // m * 10 > 2^32 - 1 >= bm
    m *= 10u;
    --e;
  }
  while (be > e) {
    if (bm > 429496729u) return -1;
    bm *= 10u;
    --be;
  }
  if (m != bm) return m < bm ? -1 : 1;
  return x.cut ? 1 : 0;
}

inline bool is_zero(const Number& x) { return x.mant == 0; }

// |x| <= bm * 10^be, as written (the kept float then is too: rounding is monotone and the
// bound is a float).
inline bool within_abs(const Number& x, uint32_t bm, int8_t be) {
  return cmp_magnitude(x, bm, be) <= 0;
}

// 0 < x <= bm * 10^be, as written and as kept.
inline bool positive_upto(const Number& x, uint32_t bm, int8_t be) {
  return !x.neg && !is_zero(x) && cmp_magnitude(x, bm, be) <= 0 && x.v > 0.0f;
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

}  // namespace bbrig

#endif  // BBLAB_NUMBER_H
