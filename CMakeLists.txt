# Native fast path of the control stack (controllers/native) and its simulation loop (solo_gym/native).
#
# Built by scikit-build-core from `pip install -e .`; the pure-Python packages are installed either way.
# Switch the extension off with the environment variable SOLO_GYM_NATIVE=0 (or
# `pip install -e . -C cmake.define.SOLO_GYM_NATIVE=OFF`): the Python backend then runs alone.
cmake_minimum_required(VERSION 3.18...3.31)
project(solo_gym_native LANGUAGES NONE)  # C++ only when the extension is built

# The environment variable wins over a value cached by an earlier configure of the same build tree.
if(DEFINED ENV{SOLO_GYM_NATIVE})
  set(SOLO_GYM_NATIVE "$ENV{SOLO_GYM_NATIVE}" CACHE BOOL "Build the native backend of the control stack" FORCE)
endif()
option(SOLO_GYM_NATIVE "Build the native backend of the control stack" ON)

# What the Python package reports about this build (controllers/native/_build.py).
function(solo_write_build_info state reason)
  file(WRITE "${CMAKE_BINARY_DIR}/_build.py"
    "\"\"\"How the native extension was built (written by CMakeLists.txt).\"\"\"\n\n"
    "STATE = \"${state}\"  # \"built\", \"off\" (switched off) or \"unavailable\"\n"
    "REASON = \"${reason}\"\n")
  install(FILES "${CMAKE_BINARY_DIR}/_build.py" DESTINATION controllers/native)
endfunction()

if(NOT SOLO_GYM_NATIVE)
  message(STATUS "solo-gym: native backend switched off (SOLO_GYM_NATIVE=${SOLO_GYM_NATIVE}); Python backend only")
  solo_write_build_info("off" "switched off at build time (SOLO_GYM_NATIVE=${SOLO_GYM_NATIVE})")
  return()
endif()

include(CheckLanguage)
check_language(CXX)
if(NOT CMAKE_CXX_COMPILER)
  message(FATAL_ERROR "solo-gym native build: no C++ compiler found. Install g++ (Debian: apt-get install g++; "
                      "scripts/dev.sh does it) or install without the native backend: SOLO_GYM_NATIVE=0 pip install -e .")
endif()
enable_language(CXX)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
# No fused multiply-adds: the native blocks round like the numpy arithmetic they mirror.
add_compile_options(-ffp-contract=off)
message(STATUS "solo-gym: building the native backend (if it fails to compile, install without it: "
               "SOLO_GYM_NATIVE=0 pip install -e .)")

find_package(Python 3.10 COMPONENTS Interpreter Development.Module REQUIRED)

# Where the build requirements (PyPI wheels) put their CMake packages and headers.
execute_process(
  COMMAND "${Python_EXECUTABLE}" -c [=[
import importlib.util, pathlib, sys
prefixes = [str(p) for p in (pathlib.Path(x) / "cmeel.prefix" for x in sys.path) if p.is_dir()]
def package_dir(name):
    spec = importlib.util.find_spec(name)
    return spec.submodule_search_locations[0] if spec else ""
import nanobind
print(";".join(prefixes))
print(nanobind.cmake_dir())
print(package_dir("osqp"))
print(package_dir("mujoco"))
]=]
  OUTPUT_VARIABLE _paths OUTPUT_STRIP_TRAILING_WHITESPACE RESULT_VARIABLE _paths_status)
if(NOT _paths_status EQUAL 0)
  message(FATAL_ERROR "solo-gym native build: could not locate the build requirements (nanobind, cmeel "
                      "packages, osqp, mujoco) with ${Python_EXECUTABLE}; install them or set SOLO_GYM_NATIVE=0")
endif()
string(REPLACE "\n" ";" _paths "${_paths}")
list(GET _paths 0 _cmeel_prefixes)
list(GET _paths 1 nanobind_DIR)
list(GET _paths 2 _osqp_dir)
list(GET _paths 3 _mujoco_dir)
string(REPLACE ":" ";" _cmeel_prefixes "${_cmeel_prefixes}")
list(PREPEND CMAKE_PREFIX_PATH ${_cmeel_prefixes})
# Forget package locations cached by an earlier build from another (temporary) build environment.
get_cmake_property(_cached CACHE_VARIABLES)
foreach(_var IN LISTS _cached)
  if(_var MATCHES "_DIR$")
    unset(${_var} CACHE)
  endif()
endforeach()

find_package(nanobind CONFIG REQUIRED)
find_package(pinocchio CONFIG REQUIRED)

set(_osqp_include "${_osqp_dir}/codegen/codegen_src/inc/public")
if(NOT EXISTS "${_osqp_include}/osqp_api_types.h")
  message(FATAL_ERROR "solo-gym native build: OSQP headers not found under ${_osqp_include} (osqp wheel)")
endif()

# --- the stack's blocks (no Python, no MuJoCo): one static library ---------------------------
set(_src "${CMAKE_CURRENT_SOURCE_DIR}/controllers/native/src")
add_library(solo_native_core STATIC
  "${_src}/robot_pinocchio.cpp"  # the only translation unit that includes pinocchio
  "${_src}/osqp_api.cpp"
  "${_src}/wbc.cpp"
  "${_src}/linear_mpc.cpp"
  "${_src}/estimator.cpp"
  "${_src}/planning.cpp"
  "${_src}/stack.cpp"
  "${_src}/ddp.cpp"
  "${_src}/ddp_models.cpp"
  "${_src}/nonlinear_mpc.cpp")
target_include_directories(solo_native_core PUBLIC "${_src}")
target_include_directories(solo_native_core SYSTEM PUBLIC "${_osqp_include}")
target_link_libraries(solo_native_core PUBLIC Eigen3::Eigen PRIVATE pinocchio::pinocchio_default
                      pinocchio::pinocchio_parsers ${CMAKE_DL_LIBS})
target_compile_options(solo_native_core PRIVATE -Wall -Wextra -Wno-unused-parameter)

# --- the Python module controllers.native._native ------------------------------------------
# One extension module for the stack's blocks, its linear MPC and its DDP (controllers/native/__init__.py loads it).
nanobind_add_module(_native NB_STATIC NOMINSIZE "${_src}/bindings.cpp" "${_src}/linear_mpc_bindings.cpp"
                    "${_src}/ddp_bindings.cpp" "${_src}/batch.cpp"
                    "${_src}/recorder_row.cpp")
target_link_libraries(_native PRIVATE solo_native_core)
# libpinocchio_* and friends live in the cmeel prefix of the same site-packages.
set_target_properties(_native PROPERTIES INSTALL_RPATH "$ORIGIN/../../cmeel.prefix/lib" BUILD_WITH_INSTALL_RPATH ON)
install(TARGETS _native LIBRARY DESTINATION controllers/native)

# --- the simulator side: solo_gym.native._plant (MuJoCo stepped from C++) ----------------------
file(GLOB _mujoco_lib "${_mujoco_dir}/libmujoco.so.*")
if(NOT _mujoco_lib OR NOT EXISTS "${_mujoco_dir}/include/mujoco/mujoco.h")
  message(FATAL_ERROR "solo-gym native build: MuJoCo library or headers not found under ${_mujoco_dir} (mujoco wheel)")
endif()
list(GET _mujoco_lib 0 _mujoco_lib)
nanobind_add_module(_plant NB_STATIC NOMINSIZE "${CMAKE_CURRENT_SOURCE_DIR}/solo_gym/native/src/mujoco_plant.cpp")
target_include_directories(_plant PRIVATE "${_src}")  # plant.h: the interface to the stack
target_include_directories(_plant SYSTEM PRIVATE "${_mujoco_dir}/include")
target_link_libraries(_plant PRIVATE "${_mujoco_lib}")
# libmujoco.so.* lives in the mujoco package of the same site-packages.
set_target_properties(_plant PROPERTIES INSTALL_RPATH "$ORIGIN/../../mujoco" BUILD_WITH_INSTALL_RPATH ON)
install(TARGETS _plant LIBRARY DESTINATION solo_gym/native)
solo_write_build_info("built" "")
