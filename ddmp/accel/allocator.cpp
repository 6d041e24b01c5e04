// A CPU allocator for torch that keeps freed large blocks for the next allocation of the same size.
//
// The low-memory mode makes glibc unmap every freed block of 1 MiB or more at once (so its peak is
// what is live), and each new activation then faults all of its pages in again: at 250k-1M faces a
// third of the fit's CPU time was the kernel's (bench/NOTES.md, "Memory"). A fit allocates the same
// sizes in every iteration, so a block kept at its free is reused at the next allocation of its
// size, already resident. The rule that keeps the peak where it was:
//
//   allocate(s), s rounded up to 2 MiB: a kept block of exactly that size is reused (resident memory
//     unchanged); else a new block is taken, after kept blocks are freed, the largest first, as far
//     as live + kept + s would pass the high mark, the most bytes live so far;
//   free(p): kept while the kept bytes stay within the cap, else freed.
//
// So our resident bytes (live + kept) never pass the high mark, and the mark rises only where
// nothing is kept any more, to what is live: the peak is that of the mode without the cache (up to
// the rounding). Blocks under 1 MiB go to the allocator that was there before. Process-wide once
// enabled (torch's allocator slot for the CPU).
#include <c10/core/Allocator.h>
#include <c10/core/CPUAllocator.h>
#include <torch/library.h>

#include <algorithm>
#include <cstdint>
#include <cstdlib>
#include <map>
#include <mutex>
#include <unordered_map>
#include <vector>

namespace {

constexpr size_t SMALL = size_t(1) << 20;   // below this: the previous allocator
constexpr size_t ROUND = size_t(2) << 20;   // sizes rounded up to (and blocks aligned at) a huge page

struct Cache {
  std::mutex mu;
  std::multimap<size_t, void*> kept;        // size -> block, freed by torch, kept for reuse
  std::unordered_map<void*, size_t> size;   // every block of ours, live or kept
  size_t kept_bytes = 0, live_bytes = 0, cap = 0;
  size_t high = 0;                          // the most live bytes so far (what the mode without it peaks at)
  int64_t hits = 0, misses = 0, evicted = 0;
};

// Never destroyed: tensors may be freed after static destruction at exit.
Cache& cache() {
  static Cache* c = new Cache();
  return *c;
}

c10::DeleterFnPtr previous_raw_deleter = nullptr;   // for a small block handed out raw (raw_allocate)

void release(void* p) {
  Cache& c = cache();
  std::unique_lock<std::mutex> lock(c.mu);
  auto found = c.size.find(p);
  if (found == c.size.end()) {            // a small block of the previous allocator, freed raw
    lock.unlock();
    if (previous_raw_deleter != nullptr) previous_raw_deleter(p); else std::free(p);
    return;
  }
  size_t n = found->second;
  c.live_bytes -= n;
  if (c.kept_bytes + n <= c.cap) {
    c.kept.emplace(n, p);
    c.kept_bytes += n;
    return;
  }
  c.size.erase(p);
  lock.unlock();
  std::free(p);
}

class CachingAllocator final : public c10::Allocator {
 public:
  explicit CachingAllocator(c10::Allocator* previous) : previous_(previous) {}

  c10::DataPtr allocate(size_t n) override {
    if (n < SMALL) return previous_->allocate(n);
    size_t s = (n + ROUND - 1) / ROUND * ROUND;
    Cache& c = cache();
    std::vector<void*> drop;
    {
      std::lock_guard<std::mutex> lock(c.mu);
      auto it = c.kept.find(s);
      if (it != c.kept.end()) {
        void* p = it->second;
        c.kept.erase(it);
        c.kept_bytes -= s;
        c.live_bytes += s;
        ++c.hits;
        return {p, p, &release, c10::Device(c10::DeviceType::CPU)};
      }
      ++c.misses;
      // free kept blocks (the largest first) only as far as live + kept + s would pass the high mark
      while (c.live_bytes + c.kept_bytes + s > c.high && !c.kept.empty()) {
        auto last = std::prev(c.kept.end());
        c.kept_bytes -= last->first;
        drop.push_back(last->second);
        c.size.erase(last->second);
        c.kept.erase(last);
      }
      c.evicted += static_cast<int64_t>(drop.size());
      c.live_bytes += s;
      // reached only with nothing kept: the mark is then what is live
      c.high = std::max(c.high, c.live_bytes + c.kept_bytes);
    }
    for (void* p : drop) std::free(p);
    void* p = nullptr;
    if (posix_memalign(&p, ROUND, s) != 0 || p == nullptr) {
      {
        std::lock_guard<std::mutex> lock(c.mu);
        c.live_bytes -= s;                  // counted above: the block never came
      }
      TORCH_CHECK_WITH(OutOfMemoryError, false, "DefaultCPUAllocator: can't allocate memory: you tried to allocate ",
                       s, " bytes (ddmp's caching allocator)");
    }
    {
      std::lock_guard<std::mutex> lock(c.mu);
      c.size.emplace(p, s);
    }
    return {p, p, &release, c10::Device(c10::DeviceType::CPU)};
  }

  // release() finds a block's size (and whose it is) from its address alone
  c10::DeleterFnPtr raw_deleter() const override { return &release; }

  void copy_data(void* dest, const void* src, std::size_t count) const override {
    default_copy_data(dest, src, count);
  }

 private:
  c10::Allocator* previous_;
};

// enable(cap): install the allocator (once; later calls set the cap and restart the high mark).
// True where it is installed.
bool enable(int64_t cap_bytes) {
  static CachingAllocator* instance = nullptr;
  {
    std::lock_guard<std::mutex> lock(cache().mu);
    cache().cap = static_cast<size_t>(cap_bytes < 0 ? 0 : cap_bytes);
    cache().high = cache().live_bytes;      // a new fit learns its own peak
  }
  if (instance == nullptr) {
    c10::Allocator* previous = c10::GetCPUAllocator();
    previous_raw_deleter = previous->raw_deleter();
    instance = new CachingAllocator(previous);
    c10::SetCPUAllocator(instance, /*priority=*/1);
  }
  return c10::GetCPUAllocator() == instance;
}

// trim(): free every kept block; returns the bytes freed.
int64_t trim() {
  Cache& c = cache();
  std::vector<void*> drop;
  size_t bytes;
  {
    std::lock_guard<std::mutex> lock(c.mu);
    bytes = c.kept_bytes;
    for (auto& kv : c.kept) {
      drop.push_back(kv.second);
      c.size.erase(kv.second);
    }
    c.kept.clear();
    c.kept_bytes = 0;
  }
  for (void* p : drop) std::free(p);
  return static_cast<int64_t>(bytes);
}

// stats(): [hits, misses, blocks evicted, bytes kept, bytes live + kept]
std::vector<int64_t> stats() {
  Cache& c = cache();
  std::lock_guard<std::mutex> lock(c.mu);
  size_t total = 0;
  for (auto& kv : c.size) total += kv.second;
  return {c.hits, c.misses, c.evicted, static_cast<int64_t>(c.kept_bytes), static_cast<int64_t>(total)};
}

}  // namespace

TORCH_LIBRARY(ddmp_alloc, m) {
  m.def("enable(int cap_bytes) -> bool", &enable);
  m.def("trim() -> int", &trim);
  m.def("stats() -> int[]", &stats);
}
