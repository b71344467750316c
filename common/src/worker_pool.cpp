#include "landmarc/worker_pool.hpp"

namespace landmarc {

unsigned WorkerPool::hardware_threads() {
  const unsigned n = std::thread::hardware_concurrency();
  return n == 0 ? 1 : n;
}

WorkerPool::WorkerPool(unsigned threads) {
  if (threads == 0) threads = hardware_threads();
  workers_.reserve(threads - 1);
  for (unsigned i = 1; i < threads; ++i) workers_.emplace_back([this] { work_loop(); });
}

WorkerPool::~WorkerPool() {
  {
    std::lock_guard lock(mutex_);
    stopping_ = true;
  }
  wake_.notify_all();
  for (auto& t : workers_) t.join();
}

// Takes indices until none is left. Indices are handed out one at a time
// under the lock: the loops this pool runs have few, coarse tasks.
void WorkerPool::run_tasks() {
  std::unique_lock lock(mutex_);
  while (next_ < job_size_) {
    const std::size_t i = next_++;
    lock.unlock();
    try {
      (*job_)(i);
    } catch (...) {
      lock.lock();
      if (!error_) error_ = std::current_exception();
      next_ = job_size_;  // stop handing out work
      continue;
    }
    lock.lock();
  }
}

void WorkerPool::work_loop() {
  std::size_t seen = 0;
  std::unique_lock lock(mutex_);
  while (true) {
    wake_.wait(lock, [&] { return stopping_ || generation_ != seen; });
    if (stopping_) return;
    seen = generation_;
    ++busy_;
    lock.unlock();
    run_tasks();
    lock.lock();
    if (--busy_ == 0) done_.notify_all();
  }
}

void WorkerPool::parallel_for(std::size_t n, const std::function<void(std::size_t)>& fn) {
  if (n == 0) return;
  if (workers_.empty() || n == 1) {
    for (std::size_t i = 0; i < n; ++i) fn(i);
    return;
  }
  {
    std::lock_guard lock(mutex_);
    job_ = &fn;
    job_size_ = n;
    next_ = 0;
    error_ = nullptr;
    ++generation_;
  }
  wake_.notify_all();
  run_tasks();
  std::unique_lock lock(mutex_);
  // Every index has been handed out; wait for the workers still on one.
  done_.wait(lock, [&] { return busy_ == 0; });
  job_ = nullptr;
  job_size_ = 0;
  if (error_) std::rethrow_exception(std::exchange(error_, nullptr));
}

}  // namespace landmarc
