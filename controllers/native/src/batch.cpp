// Many env steps in one call: StepPool runs ControlStack::run_ticks of several stacks, each
// against its own plant, on a fixed set of threads with the GIL released (solo_gym.vector.
// NativeVectorEnv). Every stack owns its state (pinocchio data, OSQP and DDP workspaces, gait,
// estimator) and every plant its MuJoCo data; the RobotModel they share is immutable. So one
// task touches nothing another task touches, and none touches a Python object: the arrays of
// commands and the plant capsules are taken (and kept alive) by the caller before the release.
//
// Scheduling: the tasks are handed out by an atomic counter (an env step's cost varies: an MPC
// period costs more than a plain tick block), the calling thread working as one of the threads.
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
    for (int i = 1; i < threads; ++i) {  // the calling thread is the first
      workers_.emplace_back([this] { work(); });
    }
  }
  ~StepPool() { stop(); }
  StepPool(const StepPool&) = delete;
  StepPool& operator=(const StepPool&) = delete;

  int threads() const { return threads_; }

  void stop() {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (stopping_) {
        return;
      }
      stopping_ = true;
    }
    wake_.notify_all();
    for (std::thread& w : workers_) {
      w.join();
    }
    workers_.clear();
  }

  // Run every task (GIL released by the caller); returns when all are done.
  void run(std::vector<Task>& tasks) {
    if (stopping_) {
      throw ValueError("the step pool is closed");
    }
    struct sigaction saved {};
    struct sigaction mine {};
    mine.sa_handler = note_sigint;
    sigemptyset(&mine.sa_mask);
    sigint_seen.store(0);
    sigaction(SIGINT, &mine, &saved);
    {
      std::lock_guard<std::mutex> lock(mutex_);
      tasks_ = &tasks;
      next_.store(0);
      pending_ = static_cast<int>(tasks.size());
      ++generation_;
    }
    wake_.notify_all();
    drain();
    {
      std::unique_lock<std::mutex> lock(mutex_);
      done_.wait(lock, [this] { return pending_ == 0 && busy_ == 0; });
      tasks_ = nullptr;
    }
    sigaction(SIGINT, &saved, nullptr);
    if (sigint_seen.load() != 0) {
      std::raise(SIGINT);  // to the handler the caller had (Python's: KeyboardInterrupt)
    }
  }

 private:
  void drain() {
    std::vector<Task>& tasks = *tasks_;
    const int n = static_cast<int>(tasks.size());
    int finished = 0;
    for (int i = next_.fetch_add(1); i < n; i = next_.fetch_add(1)) {
      run_task(tasks[i]);
      ++finished;
    }
    if (finished > 0) {
      std::lock_guard<std::mutex> lock(mutex_);
      pending_ -= finished;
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
  long generation_ = 0;
  bool stopping_ = false;
};

const Plant& plant_from(nb::capsule plant) {
  if (std::string(plant.name()) != SOLO_PLANT_CAPSULE) {
    throw ValueError("expected a " SOLO_PLANT_CAPSULE " capsule");
  }
  return *static_cast<const Plant*>(plant.data());
}

using Commands = nb::ndarray<const double, nb::shape<-1, 3>, nb::c_contig, nb::device::cpu>;

}  // namespace

void bind_batch(nb::module_& m) {
  nb::class_<StepPool>(m, "StepPool",
                       "A fixed set of threads running ControlStack.run_ticks of many stacks in one call.")
      .def(nb::init<int>(), "threads"_a)
      .def_prop_ro("threads", &StepPool::threads)
      .def("close", &StepPool::stop, "Join the threads (again: nothing).")
      .def(
          "run_ticks",
          [](StepPool& self, const std::vector<ControlStack*>& stacks, const std::vector<nb::capsule>& plants,
             const std::vector<Commands>& commands) {
            const std::size_t n = stacks.size();
            if (plants.size() != n || commands.size() != n) {
              throw ValueError("run_ticks: expected as many plants and command arrays as stacks, got " +
                               std::to_string(stacks.size()) + " stacks, " + std::to_string(plants.size()) +
                               " plants, " + std::to_string(commands.size()) + " command arrays");
            }
            std::vector<Task> tasks(n);
            for (std::size_t i = 0; i < n; ++i) {
              if (stacks[i] == nullptr) {
                throw ValueError("run_ticks: stack " + std::to_string(i) + " is None");
              }
              for (std::size_t j = 0; j < i; ++j) {
                if (stacks[j] == stacks[i]) {  // two threads on one stack's state
                  throw ValueError("run_ticks: stack " + std::to_string(i) + " is also stack " + std::to_string(j));
                }
              }
              tasks[i].stack = stacks[i];
              tasks[i].plant = &plant_from(plants[i]);
              for (std::size_t j = 0; j < i; ++j) {
                if (tasks[j].plant->self == tasks[i].plant->self) {
                  throw ValueError("run_ticks: plant " + std::to_string(i) + " is also plant " + std::to_string(j));
                }
              }
              tasks[i].commands = commands[i].data();
              tasks[i].n = static_cast<int>(commands[i].shape(0));
            }
            {
              nb::gil_scoped_release release;
              self.run(tasks);
            }
            std::vector<nb::tuple> out;
            out.reserve(n);
            for (const Task& t : tasks) {
              out.push_back(nb::make_tuple(t.ticks, t.diverged, t.error, t.message));
            }
            return out;
          },
          "stacks"_a, "plants"_a, "commands"_a,
          "Run stacks[i].run_ticks(plants[i], commands[i]) for every i on the pool's threads, the GIL "
          "released; return one (ticks, diverged, error_kind, message) per stack (error_kind 0: none, "
          "1: ValueError, 2: ControllerError, 3: another C++ exception).");
}

}  // namespace solo
