#pragma once
// A fixed set of worker threads for data-parallel loops: parallel_for(n, fn)
// calls fn(0) ... fn(n - 1), each exactly once, spread over the workers and
// the calling thread, and returns when all are done. The first exception a
// call throws is rethrown to the caller once the loop has stopped.

#include <algorithm>
#include <condition_variable>
#include <cstddef>
#include <exception>
#include <functional>
#include <mutex>
#include <thread>
#include <utility>
#include <vector>

namespace landmarc {

class WorkerPool {
 public:
  // `threads` counts the calling thread too: 1 runs everything inline. 0
  // means the machine's cores.
  explicit WorkerPool(unsigned threads = 0);
  ~WorkerPool();
  WorkerPool(const WorkerPool&) = delete;
  WorkerPool& operator=(const WorkerPool&) = delete;

  unsigned size() const { return static_cast<unsigned>(workers_.size()) + 1; }

  // Not reentrant: one loop at a time per pool.
  void parallel_for(std::size_t n, const std::function<void(std::size_t)>& fn);

  static unsigned hardware_threads();

 private:
  void work_loop();
  void run_tasks();

  std::vector<std::thread> workers_;
  std::mutex mutex_;
  std::condition_variable wake_, done_;
  const std::function<void(std::size_t)>* job_ = nullptr;
  std::size_t job_size_ = 0;
  std::size_t next_ = 0;  // next index to hand out (under mutex_)
  std::size_t busy_ = 0;  // workers inside the current loop
  std::size_t generation_ = 0;
  bool stopping_ = false;
  std::exception_ptr error_;
};

// fn(0) ... fn(n - 1): on the pool in runs of `run` consecutive indices (so
// that handing out work costs little beside a small fn), inline without a
// pool or with a pool of one.
template <typename F>
void for_each_in_runs(WorkerPool* pool, std::size_t n, F&& fn, std::size_t run = 64) {
  if (!pool || pool->size() <= 1 || n <= run) {
    for (std::size_t i = 0; i < n; ++i) fn(i);
    return;
  }
  pool->parallel_for((n + run - 1) / run, [&](std::size_t r) {
    for (std::size_t i = r * run; i < std::min(n, (r + 1) * run); ++i) fn(i);
  });
}

}  // namespace landmarc
