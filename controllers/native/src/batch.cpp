// Many env steps in one call: StepPool runs ControlStack::run_ticks of several stacks, each
// against its own plant, on a fixed set of threads with the GIL released (solo_gym.vector.
// NativeVectorEnv). Every stack owns its state (pinocchio data, OSQP and DDP workspaces, gait,
// estimator) and every plant its MuJoCo data; the RobotModel they share is immutable. So one
// task touches nothing another task touches, and none touches a Python object: the arrays of
// commands and the plant capsules are taken (and kept alive) by the caller before the release.
//
// Scheduling: the tasks are handed out by an atomic counter (an env step's cost varies: an MPC
// period costs more than a plain tick block). start() hands them to the threads but the first
// and returns; each wait() runs one more on the calling thread (the first of the threads) while
// there are any and reports the tasks done so far, so the caller closes finished env steps in
// Python (and resets ended episodes) between two of its tasks while the other threads run theirs;
// run_ticks is the two in one call.
// Ctrl-C: OSQP swaps the SIGINT handler in and out around each solve through one static slot,
// which two concurrent solves corrupt (the last one out can leave OSQP's handler installed for
// good). The pool saves the handler before a batch and puts it back after, and raises SIGINT
// again in the calling thread when one came during the batch, so Python sees Ctrl-C.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include <atomic>
#include <condition_variable>
#include <csignal>
#include <signal.h>
#include <exception>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "stack.hpp"

namespace nb = nanobind;
using namespace nb::literals;

namespace solo {
namespace {

// What happened to one env's step: the kinds are those of the translator in bindings.cpp.
enum ErrorKind : int { NO_ERROR = 0, VALUE_ERROR = 1, CONTROLLER_ERROR = 2, OTHER_ERROR = 3 };

struct Task {
  ControlStack* stack = nullptr;
  const Plant* plant = nullptr;
  const double* commands = nullptr;
  int n = 0;
  // results
  int ticks = 0;
  bool diverged = false;
  int error = NO_ERROR;
  std::string message;
};

void run_task(Task& t) {
  try {
    t.ticks = t.stack->run_ticks(*t.plant, t.commands, t.n, t.diverged);
  } catch (const ValueError& e) {
    t.ticks = t.stack->last_run_ticks;
    t.error = VALUE_ERROR;
    t.message = e.what();
  } catch (const ControllerError& e) {
    t.ticks = t.stack->last_run_ticks;
    t.error = CONTROLLER_ERROR;
    t.message = e.what();
  } catch (const std::exception& e) {
    t.ticks = t.stack->last_run_ticks;
    t.error = OTHER_ERROR;
    t.message = e.what();
  } catch (...) {
    t.ticks = t.stack->last_run_ticks;
    t.error = OTHER_ERROR;
    t.message = "unknown C++ exception";
  }
}

std::atomic<int> sigint_seen{0};
extern "C" void note_sigint(int) { sigint_seen.store(1); }

class StepPool {
 public:
  explicit StepPool(int threads) : threads_(threads) {
    if (threads < 1) {
      throw ValueError("threads must be a positive integer, got " + std::to_string(threads));
    }
    for (int i = 1; i < threads; ++i) {  // the calling thread is the first (in wait())
      workers_.emplace_back([this] { work(); });
    }
  }
  ~StepPool() { stop(); }
  StepPool(const StepPool&) = delete;
  StepPool& operator=(const StepPool&) = delete;

  int threads() const { return threads_; }
  bool running() const { return tasks_ != nullptr; }

  void stop() {
    {
      std::unique_lock<std::mutex> lock(mutex_);
      if (stopping_) {
        return;
      }
      done_.wait(lock, [this] { return pending_ == 0 && busy_ == 0; });  // a batch under way ends first
      stopping_ = true;
    }
    wake_.notify_all();
    for (std::thread& w : workers_) {
      w.join();
    }
    workers_.clear();
  }

  // Start every task on the threads and return (the caller holds the tasks until wait() says all are done).
  void start(std::vector<Task>& tasks) {
    if (stopping_) {
      throw ValueError("the step pool is closed");
    }
    if (tasks_ != nullptr) {
      throw ValueError("the step pool runs a batch already: wait for it first");
    }
    struct sigaction mine {};
    mine.sa_handler = note_sigint;
    sigemptyset(&mine.sa_mask);
    sigint_seen.store(0);
    sigaction(SIGINT, &mine, &saved_sigint_);
    {
      std::lock_guard<std::mutex> lock(mutex_);
      tasks_ = &tasks;
      next_.store(0);
      pending_ = static_cast<int>(tasks.size());
      finished_.clear();
      reported_ = 0;
      ++generation_;
    }
    wake_.notify_all();
  }

  // Run a task not yet taken, if any, on the calling thread (GIL released by the caller), else
  // block until a task not yet reported is done; return the indices of those done since the last
  // call, in the order they finished. Empty: all were reported and the batch is over (the SIGINT
  // handler back, a Ctrl-C of the batch raised again).
  std::vector<int> wait() {
    std::vector<int> out;
    bool over = false;
    if (tasks_ == nullptr) {
      return out;
    }
    const std::size_t n = tasks_->size();
    const int i = next_.fetch_add(1);
    if (i < static_cast<int>(n)) {  // the calling thread works as one of the threads
      run_task((*tasks_)[static_cast<std::size_t>(i)]);
      std::lock_guard<std::mutex> lock(mutex_);
      finished_.push_back(i);
      --pending_;
    }
    {
      std::unique_lock<std::mutex> lock(mutex_);
      done_.wait(lock, [&] { return finished_.size() > reported_ || (reported_ == n && busy_ == 0); });
      out.assign(finished_.begin() + static_cast<long>(reported_), finished_.end());
      reported_ = finished_.size();
      if (out.empty()) {
        tasks_ = nullptr;
        over = true;
      }
    }
    if (over) {
      sigaction(SIGINT, &saved_sigint_, nullptr);
      if (sigint_seen.load() != 0) {
        std::raise(SIGINT);  // to the handler the caller had (Python's: KeyboardInterrupt)
      }
    }
    return out;
  }

  // Run every task; return when all are done.
  void run(std::vector<Task>& tasks) {
    start(tasks);
    while (!wait().empty()) {
    }
  }

 private:
  void drain() {
    std::vector<Task>& tasks = *tasks_;
    const int n = static_cast<int>(tasks.size());
    for (int i = next_.fetch_add(1); i < n; i = next_.fetch_add(1)) {
      run_task(tasks[i]);
      {
        std::lock_guard<std::mutex> lock(mutex_);
        finished_.push_back(i);
        --pending_;
      }
      done_.notify_all();
    }
  }

  void work() {
    long seen = 0;
    for (;;) {
      {
        std::unique_lock<std::mutex> lock(mutex_);
        wake_.wait(lock, [&] { return stopping_ || (generation_ != seen && tasks_ != nullptr); });
        if (stopping_) {
          return;
        }
        seen = generation_;
        ++busy_;
      }
      drain();
      {
        std::lock_guard<std::mutex> lock(mutex_);
        --busy_;
      }
      done_.notify_all();
    }
  }

  int threads_;
  std::vector<std::thread> workers_;
  std::mutex mutex_;
  std::condition_variable wake_, done_;
  std::vector<Task>* tasks_ = nullptr;
  std::atomic<int> next_{0};
  int pending_ = 0, busy_ = 0;
  std::vector<int> finished_;
  std::size_t reported_ = 0;
  long generation_ = 0;
  bool stopping_ = false;
  struct sigaction saved_sigint_ {};
};

// A batch started with StepPool.start: the tasks and the Python objects they point into, kept
// alive until the batch is over.
struct Batch {
  std::vector<Task> tasks;
  std::vector<nb::object> keep;
};

const Plant& plant_from(nb::capsule plant) {
  if (std::string(plant.name()) != SOLO_PLANT_CAPSULE) {
    throw ValueError("expected a " SOLO_PLANT_CAPSULE " capsule");
  }
  return *static_cast<const Plant*>(plant.data());
}

using Commands = nb::ndarray<const double, nb::shape<-1, 3>, nb::c_contig, nb::device::cpu>;

// The tasks of stacks[i].run_ticks(plants[i], commands[i]), every stack and plant distinct; the
// Python objects they point into appended to ``keep``.
std::vector<Task> make_tasks(const std::vector<nb::object>& stacks, const std::vector<nb::object>& plants,
                             const std::vector<nb::object>& commands, std::vector<nb::object>& keep) {
  const std::size_t n = stacks.size();
  if (plants.size() != n || commands.size() != n) {
    throw ValueError("run_ticks: expected as many plants and command arrays as stacks, got " + std::to_string(n) +
                     " stacks, " + std::to_string(plants.size()) + " plants, " + std::to_string(commands.size()) +
                     " command arrays");
  }
  std::vector<Task> tasks(n);
  for (std::size_t i = 0; i < n; ++i) {
    if (stacks[i].is_none()) {
      throw ValueError("run_ticks: stack " + std::to_string(i) + " is None");
    }
    tasks[i].stack = nb::cast<ControlStack*>(stacks[i]);
    for (std::size_t j = 0; j < i; ++j) {
      if (tasks[j].stack == tasks[i].stack) {  // two threads on one stack's state
        throw ValueError("run_ticks: stack " + std::to_string(i) + " is also stack " + std::to_string(j));
      }
    }
    tasks[i].plant = &plant_from(nb::cast<nb::capsule>(plants[i]));
    for (std::size_t j = 0; j < i; ++j) {
      if (tasks[j].plant->self == tasks[i].plant->self) {
        throw ValueError("run_ticks: plant " + std::to_string(i) + " is also plant " + std::to_string(j));
      }
    }
    Commands rows = nb::cast<Commands>(commands[i]);
    tasks[i].commands = rows.data();
    tasks[i].n = static_cast<int>(rows.shape(0));
    keep.push_back(stacks[i]);
    keep.push_back(plants[i]);
    keep.push_back(commands[i]);
  }
  return tasks;
}

nb::tuple task_result(const Task& t) { return nb::make_tuple(t.ticks, t.diverged, t.error, t.message); }

// The pool as Python holds it: the batch started by start() lives here until wait() ends it.
struct PyStepPool : StepPool {
  using StepPool::StepPool;
  ~PyStepPool() { stop(); }  // the threads done with the batch before it goes
  Batch batch;
};

}  // namespace

void bind_batch(nb::module_& m) {
  nb::class_<PyStepPool>(m, "StepPool",
                         "A fixed set of threads running ControlStack.run_ticks of many stacks in one call.")
      .def(nb::init<int>(), "threads"_a)
      .def_prop_ro("threads", &PyStepPool::threads)
      .def_prop_ro("running", &PyStepPool::running, "Whether a batch started by start() is not over.")
      .def("close", &PyStepPool::stop, "Join the threads, after the batch under way if any (again: nothing).")
      .def(
          "run_ticks",
          [](PyStepPool& self, const std::vector<nb::object>& stacks, const std::vector<nb::object>& plants,
             const std::vector<nb::object>& commands) {
            std::vector<nb::object> keep;
            std::vector<Task> tasks = make_tasks(stacks, plants, commands, keep);
            {
              nb::gil_scoped_release release;
              self.run(tasks);
            }
            std::vector<nb::tuple> out;
            out.reserve(tasks.size());
            for (const Task& t : tasks) {
              out.push_back(task_result(t));
            }
            return out;
          },
          "stacks"_a, "plants"_a, "commands"_a,
          "Run stacks[i].run_ticks(plants[i], commands[i]) for every i on the pool's threads, the GIL "
          "released; return one (ticks, diverged, error_kind, message) per stack (error_kind 0: none, "
          "1: ValueError, 2: ControllerError, 3: another C++ exception).")
      .def(
          "start",
          [](PyStepPool& self, const std::vector<nb::object>& stacks, const std::vector<nb::object>& plants,
             const std::vector<nb::object>& commands) {
            if (self.running()) {
              throw ValueError("the step pool runs a batch already: wait() until it is over first");
            }
            std::vector<nb::object> keep;
            self.batch.tasks = make_tasks(stacks, plants, commands, keep);
            self.batch.keep = std::move(keep);
            self.start(self.batch.tasks);
          },
          "stacks"_a, "plants"_a, "commands"_a,
          "Start the tasks of run_ticks on the pool's threads and return at once: the caller goes on with "
          "Python (touching none of these stacks and plants) and collects them with wait().")
      .def(
          "wait",
          [](PyStepPool& self) {
            std::vector<int> done;
            {
              nb::gil_scoped_release release;
              done = self.wait();
            }
            std::vector<nb::tuple> out;
            out.reserve(done.size());
            for (int i : done) {
              const Task& t = self.batch.tasks[static_cast<std::size_t>(i)];
              out.push_back(nb::make_tuple(i, t.ticks, t.diverged, t.error, t.message));
            }
            if (done.empty()) {  // the batch is over
              self.batch.tasks.clear();
              self.batch.keep.clear();
            }
            return out;
          },
          "Run one task of the started batch not yet taken on this thread, if any, else wait until one is done "
          "(the GIL released); return (index, ticks, diverged, error_kind, message) of each done since the last "
          "call, in the order they finished; [] once all were returned (the batch is then over).");
}

}  // namespace solo
