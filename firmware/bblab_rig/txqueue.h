// txqueue.h - a small byte ring for reply lines, drained to the UART without blocking.
#ifndef BBLAB_TXQUEUE_H
#define BBLAB_TXQUEUE_H

#include <stdint.h>

namespace bbrig {

// Fixed-size FIFO of N bytes (N <= 255). Whole lines go in; any number of bytes come out.
template <uint8_t N>
class TxQueue {
 public:
  TxQueue() : head_(0), count_(0) {}

  uint8_t size() const { return count_; }
  uint8_t space() const { return (uint8_t)(N - count_); }
  bool empty() const { return count_ == 0; }
  void clear() { head_ = count_ = 0; }

  // Append n bytes; all or nothing. Returns false (and appends nothing) if they don't fit.
  bool push(const char* s, uint8_t n) {
    if (n > space()) return false;
    for (uint8_t k = 0; k < n; ++k) {
      uint16_t at = (uint16_t)head_ + count_;
      buf_[at % N] = s[k];
      ++count_;
    }
    return true;
  }

  // The longest contiguous run of queued bytes from the front: *p and its length.
  uint8_t front(const char** p) const {
    *p = buf_ + head_;
    uint8_t run = (uint8_t)(N - head_);
    return count_ < run ? count_ : run;
  }

  // Drop n bytes from the front (n <= size()).
  void pop(uint8_t n) {
    if (n > count_) n = count_;
    head_ = (uint8_t)(((uint16_t)head_ + n) % N);
    count_ = (uint8_t)(count_ - n);
  }

 private:
  char buf_[N];
  uint8_t head_;
  uint8_t count_;
};

}  // namespace bbrig

#endif  // BBLAB_TXQUEUE_H
