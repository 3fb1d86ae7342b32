// Many env steps in one call: StepPool runs the native part of several envs' steps
// (ControlStack::env_step: the residual, the plant's step opened, the ticks, the step closed and
// the state read), each stack against its own plant, on a fixed set of threads with the GIL
// released (solo_gym.vector.NativeVectorEnv). Every stack owns its state (pinocchio data, OSQP and DDP workspaces, gait,
// estimator) and every plant its MuJoCo data; the RobotModel they share is immutable. So one
// task touches nothing another task touches, and none touches a Python object: the arrays of
// the step and the plant capsules are taken (and kept alive) by the caller before the release.
//
// Scheduling: a batch is opened, then its tasks are added one by one (each env's as soon as its
// step is begun in Python), every thread but the caller's taking the next as it comes (an env
// step's cost varies: an MPC period costs more than a plain tick block). Each wait() reports the
// tasks done since the last one, or when there are none runs one more on the calling thread (the
// first of the threads) while any is left, so the caller closes finished env steps in Python (and
// resets ended episodes) between two of its tasks while the other threads run theirs.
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

#include <nanobind/eigen/dense.h>
#include <nanobind/stl/optional.h>

#include "stack.hpp"
#include "step_arrays.hpp"

namespace nb = nanobind;
using namespace nb::literals;

namespace solo {
namespace {

struct Task {
  ControlStack* stack = nullptr;
  const Plant* plant = nullptr;
  EnvStep step;  // its arrays and, once run, its results (ControlStack::env_step never throws)
};

void run_task(Task& t) { t.stack->env_step(*t.plant, t.step); }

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
  int added() const { return added_; }

  // Join the threads once no task is running; the tasks of a batch not yet taken are not run.
  void stop() {
    bool open_batch = false;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      if (stopping_) {
        return;
      }
      done_.wait(lock, [this] { return busy_ == 0; });
      stopping_ = true;
      open_batch = tasks_ != nullptr;
      tasks_ = nullptr;
    }
    wake_.notify_all();
    for (std::thread& w : workers_) {
      w.join();
    }
    workers_.clear();
    if (open_batch) {
      sigaction(SIGINT, &saved_sigint_, nullptr);
    }
  }

  // Open a batch on ``tasks``, none ready yet: add() hands them to the threads one by one (the
  // caller keeps the vector, sized for all of them, until wait() says the batch is over).
  void open(std::vector<Task>& tasks) {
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
    std::lock_guard<std::mutex> lock(mutex_);
    tasks_ = &tasks;
    added_ = next_ = 0;
    sealed_ = false;
    finished_.clear();
    reported_ = 0;
  }

  // Hand the next task of the open batch (filled in by the caller) to the threads.
  void add() {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (tasks_ == nullptr || sealed_) {
        throw ValueError("the step pool has no open batch to add to: open() one first");
      }
      if (added_ == static_cast<int>(tasks_->size())) {
        throw ValueError("the batch is full: " + std::to_string(added_) + " tasks");
      }
      ++added_;
    }
    wake_.notify_one();
  }

  // Return the indices of the tasks done since the last call, in the order they finished; when
  // there are none, first run a task not yet taken on the calling thread (GIL released by the
  // caller), if any, else block until one is done. The caller's Python work on the tasks done
  // goes first: only its thread can do it, any thread can run a task. The first call ends the
  // adding. Empty: all were reported and the batch is over (the SIGINT handler back, a Ctrl-C of
  // the batch raised again).
  std::vector<int> wait() {
    std::vector<int> out;
    std::unique_lock<std::mutex> lock(mutex_);
    if (tasks_ == nullptr) {
      return out;
    }
    sealed_ = true;
    if (finished_.size() == reported_ && next_ < added_) {  // the calling thread works as one of the threads
      run_next(lock);
    }
    done_.wait(lock, [&] { return finished_.size() > reported_ || (reported_ == added_ && busy_ == 0); });
    out.assign(finished_.begin() + static_cast<long>(reported_), finished_.end());
    reported_ = finished_.size();
    if (!out.empty()) {
      return out;
    }
    tasks_ = nullptr;  // the batch is over
    lock.unlock();
    sigaction(SIGINT, &saved_sigint_, nullptr);
    if (sigint_seen.load() != 0) {
      std::raise(SIGINT);  // to the handler the caller had (Python's: KeyboardInterrupt)
    }
    return out;
  }

 private:
  // Take the next ready task and run it, the lock released meanwhile.
  void run_next(std::unique_lock<std::mutex>& lock) {
    const int i = next_++;
    ++busy_;
    Task& task = (*tasks_)[static_cast<std::size_t>(i)];
    lock.unlock();
    run_task(task);
    lock.lock();
    --busy_;
    finished_.push_back(i);
  }

  void work() {
    std::unique_lock<std::mutex> lock(mutex_);
    for (;;) {
      wake_.wait(lock, [&] { return stopping_ || (tasks_ != nullptr && next_ < added_); });
      if (stopping_) {
        return;
      }
      run_next(lock);
      done_.notify_all();
    }
  }

  int threads_;
  std::vector<std::thread> workers_;
  std::mutex mutex_;
  std::condition_variable wake_, done_;
  std::vector<Task>* tasks_ = nullptr;  // the batch under way (null: none)
  int added_ = 0, next_ = 0, busy_ = 0;  // tasks handed to the threads, taken, running
  bool sealed_ = false;                  // no more tasks to come (the first wait())
  std::vector<int> finished_;
  std::size_t reported_ = 0;
  bool stopping_ = false;
  struct sigaction saved_sigint_ {};
};

// A batch opened with StepPool.open: its tasks and the Python objects they point into, kept
// alive until the batch is over.
struct StepArrays {
  StepCommands commands;
  StepRows rows;
  std::optional<StepNoise> noise;
  std::optional<StepObs> obs;
  StepReadout readout;
};
struct Batch {
  std::vector<Task> tasks;
  std::vector<nb::object> keep;
  std::vector<StepArrays> arrays;
};

const Plant& plant_from(nb::capsule plant) {
  if (std::string(plant.name()) != SOLO_PLANT_CAPSULE) {
    throw ValueError("expected a " SOLO_PLANT_CAPSULE " capsule");
  }
  return *static_cast<const Plant*>(plant.data());
}

// The pool as Python holds it: the batch opened by open() lives here until wait() ends it.
struct PyStepPool : StepPool {
  using StepPool::StepPool;
  ~PyStepPool() { stop(); }  // the threads done with the batch's running tasks before it goes
  Batch batch;

  void open_batch(int n) {
    if (n < 0) {
      throw ValueError("open: expected a number of tasks >= 0, got " + std::to_string(n));
    }
    if (running()) {
      throw ValueError("the step pool runs a batch already: wait() until it is over first");
    }
    batch.tasks.assign(static_cast<std::size_t>(n), Task{});
    batch.keep.clear();
    batch.arrays.clear();
    batch.arrays.reserve(static_cast<std::size_t>(n));
    open(batch.tasks);
  }

  // Fill the next task with stack.env_step(plant, ...), the stack and plant distinct from those of
  // the tasks before, and hand it to the threads; the Python objects it points into kept.
  void add_task(const nb::object& stack, nb::capsule plant, const Feet2& residual, const StepCommands& commands,
                const StepRows& rows, int truth_column, const std::optional<StepNoise>& noise, bool observe,
                const std::optional<StepObs>& obs, const StepReadout& readout) {
    const std::size_t k = static_cast<std::size_t>(added());
    if (!running() || k >= batch.tasks.size()) {
      add();  // raises: no open batch, or a full one
    }
    if (stack.is_none()) {
      throw ValueError("add: stack " + std::to_string(k) + " is None");
    }
    Task task;
    task.stack = nb::cast<ControlStack*>(stack);
    task.plant = &plant_from(plant);
    for (std::size_t j = 0; j < k; ++j) {
      if (batch.tasks[j].stack == task.stack) {  // two threads on one stack's state
        throw ValueError("add: stack " + std::to_string(k) + " is also stack " + std::to_string(j));
      }
      if (batch.tasks[j].plant->self == task.plant->self) {
        throw ValueError("add: plant " + std::to_string(k) + " is also plant " + std::to_string(j));
      }
    }
    task.step = env_step_of(residual, commands, rows, truth_column, noise, observe, obs, readout);
    batch.tasks[k] = std::move(task);
    batch.keep.push_back(stack);
    batch.keep.push_back(plant);
    batch.arrays.push_back(StepArrays{commands, rows, noise, obs, readout});  // each keeps its Python array
    add();
  }
};

}  // namespace

void bind_batch(nb::module_& m) {
  nb::class_<PyStepPool>(m, "StepPool",
                         "A fixed set of threads running the native part of many env steps (ControlStack.env_step) in one call.")
      .def(nb::init<int>(), "threads"_a)
      .def_prop_ro("threads", &PyStepPool::threads)
      .def_prop_ro("running", &PyStepPool::running, "Whether a batch opened by open() is not over.")
      .def("close", &PyStepPool::stop,
           "Join the threads once the tasks running are done (the batch's others are not run; again: nothing).")
      .def("open", &PyStepPool::open_batch, "n"_a,
           "Open a batch of up to n tasks: add() hands each to the threads (they start on it at once), wait() "
           "collects them.")
      .def("add", &PyStepPool::add_task, "stack"_a, "plant"_a, "residual"_a, "commands"_a, "rows"_a,
           "truth_column"_a, "noise"_a.none(), "observe"_a, "obs"_a.none(), "readout"_a,
           "Add stack.env_step(plant, ...) to the open batch, task index: the number added before; the caller "
           "goes on with Python (touching none of the batch's stacks, plants and arrays) and collects it with "
           "wait().")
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
              out.push_back(nb::make_tuple(i, env_step_result(*t.stack, t.step)));
            }
            if (done.empty()) {  // the batch is over
              self.batch.tasks.clear();
              self.batch.keep.clear();
              self.batch.arrays.clear();
            }
            return out;
          },
          "Return (index, the step's results as ControlStack.env_step returns them) of each task done since the "
          "last call, in the order they finished; when none is, first run one not yet taken on this thread, if "
          "any, else wait until one is done (the GIL released; the first call ends the adding); [] once all were "
          "returned (the batch is then over).");
}

}  // namespace solo
