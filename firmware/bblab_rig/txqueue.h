// txqueue.h - a small byte ring for reply lines, drained to the UART without blocking.
#ifndef BBLAB_TXQUEUE_H
#define BBLAB_TXQUEUE_H

#include <stdint.h>
#include <string.h>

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
  // Indices wrap by comparison, not %: a modulo by a non-power of two is a division on the AVR.
  bool push(const char* s, uint8_t n) {
    if (n > space()) return false;
    uint8_t at = (uint8_t)(N - head_ > count_ ? head_ + count_ : count_ - (N - head_));
    uint8_t first = (uint8_t)(N - at);         // room before the end of the buffer
    if (first > n) first = n;
    memcpy(buf_ + at, s, first);
    memcpy(buf_, s + first, (size_t)(n - first));
    count_ = (uint8_t)(count_ + n);
    return true;
  }

  // n bytes of room in one piece at the back, or nullptr: write them, then commit(n). (An
  // empty queue always has its whole buffer in one piece: pop() rewinds it.)
  char* tail_run(uint8_t n) {
    if (n > space()) return nullptr;
    uint8_t at = (uint8_t)(N - head_ > count_ ? head_ + count_ : count_ - (N - head_));
    uint8_t room = at >= head_ ? (uint8_t)(N - at) : (uint8_t)(head_ - at);
    return room >= n ? buf_ + at : nullptr;
  }
  void commit(uint8_t n) { count_ = (uint8_t)(count_ + n); }

  // The longest contiguous run of queued bytes from the front: *p and its length.
  uint8_t front(const char** p) const {
    *p = buf_ + head_;
    uint8_t run = (uint8_t)(N - head_);
    return count_ < run ? count_ : run;
  }

  // Drop n bytes from the front (n <= size()).
  void pop(uint8_t n) {
    if (n > count_) n = count_;
    uint8_t run = (uint8_t)(N - head_);
    head_ = (uint8_t)(n < run ? head_ + n : n - run);
    count_ = (uint8_t)(count_ - n);
    if (count_ == 0) head_ = 0;
  }

 private:
  char buf_[N];
  uint8_t head_;
  uint8_t count_;
};

}  // namespace bbrig

#endif  // BBLAB_TXQUEUE_H
