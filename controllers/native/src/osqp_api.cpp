#include "osqp_api.hpp"

#include <dlfcn.h>

#include <mutex>
#include <stdexcept>

namespace solo {

namespace {
OsqpApi g_api;
std::mutex g_mutex;

template <typename F>
void resolve(void* handle, const char* name, F& out, const std::string& path) {
  void* symbol = dlsym(handle, name);
  if (symbol == nullptr) {
    throw std::runtime_error(std::string("OSQP symbol ") + name + " not found in " + path);
  }
  out = reinterpret_cast<F>(symbol);
}
}  // namespace

const OsqpApi& load_osqp(const std::string& path) {
  std::lock_guard<std::mutex> lock(g_mutex);
  if (g_api.loaded()) {
    return g_api;
  }
  // The module is already loaded by Python: this only takes a reference to it.
  void* handle = dlopen(path.c_str(), RTLD_NOW | RTLD_LOCAL);
  if (handle == nullptr) {
    const char* error = dlerror();
    throw std::runtime_error("cannot open the OSQP library " + path + ": " + (error ? error : "unknown error"));
  }
  OsqpApi api;
  resolve(handle, "osqp_set_default_settings", api.set_default_settings, path);
  resolve(handle, "osqp_setup", api.setup, path);
  resolve(handle, "osqp_solve", api.solve, path);
  resolve(handle, "osqp_cleanup", api.cleanup, path);
  resolve(handle, "osqp_update_data_vec", api.update_data_vec, path);
  resolve(handle, "osqp_update_data_mat", api.update_data_mat, path);
  resolve(handle, "osqp_update_rho", api.update_rho, path);
  resolve(handle, "osqp_warm_start", api.warm_start, path);
  resolve(handle, "osqp_version", api.version, path);
  g_api = api;
  return g_api;
}

const OsqpApi& osqp_api() {
  if (!g_api.loaded()) {
    throw std::runtime_error("OSQP API not loaded (controllers.native loads it at import)");
  }
  return g_api;
}

}  // namespace solo
