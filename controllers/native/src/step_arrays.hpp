// The arrays of an env step's native part as Python hands them (ControlStack.env_step in
// bindings.cpp, StepPool.add in batch.cpp), and its results as Python values.
#pragma once

#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include <optional>

#include "stack.hpp"

namespace solo {

namespace nb = nanobind;

using StepCommands = nb::ndarray<const double, nb::shape<-1, 3>, nb::c_contig, nb::device::cpu>;
using StepRows = nb::ndarray<double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using StepNoise = nb::ndarray<const double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using StepObs = nb::ndarray<double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using StepReadout = nb::ndarray<double, nb::shape<SOLO_PLANT_READOUT_SIZE>, nb::c_contig, nb::device::cpu>;

// The step's arguments, checked (bindings.cpp); the arrays stay the caller's, alive while it runs.
EnvStep env_step_of(const Feet2& residual, const StepCommands& commands, const StepRows& rows, int truth_column,
                    const std::optional<StepNoise>& noise, bool observe, const std::optional<StepObs>& obs,
                    const StepReadout& readout);

// What the step gives Python (bindings.cpp; controllers.native.stack.NativeTickCore.env_step reads it).
nb::tuple env_step_result(const ControlStack& stack, const EnvStep& step);

}  // namespace solo
