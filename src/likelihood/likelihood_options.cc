#include "levgp/likelihood/likelihood_options.h"

#include <string>

#include "levgp/linalg/mpi_session.h"

namespace levgp {

const char* ToString(GradientMethod method) {
  return method == GradientMethod::kStochastic ? "stochastic" : "exact";
}

bool FromString(const std::string& text, GradientMethod* method) {
  if (text == "exact") {
    *method = GradientMethod::kExact;
  } else if (text == "stochastic") {
    *method = GradientMethod::kStochastic;
  } else {
    return false;
  }
  return true;
}

bool LikelihoodOptions::IsValid(std::string* error) const {
  auto fail = [error](const std::string& what) {
    if (error) *error = what;
    return false;
  };
  if (dense_below < 0) return fail("dense_below must be non-negative");
  if (!(max_sparse_density > 0.0 && max_sparse_density <= 1.0))
    return fail("max_sparse_density must lie in (0, 1]");
  if (probes < 2) return fail("probes must be at least 2 (the standard error needs two)");
  if (threads < 0) return fail("threads must be non-negative (0 = OpenMP default)");
  if (!(max_memory_bytes >= 0.0)) return fail("max_memory_bytes must be >= 0 (0 = default share)");
  if (full_scale_above < 0) return fail("full_scale_above must be non-negative");
  if (probed_diagonal_above < 0) return fail("probed_diagonal_above must be non-negative");
  if (mumps_min_samples < 0) return fail("mumps_min_samples must be non-negative");
  if (!(probe_distance > 0.0 && std::isfinite(probe_distance)))
    return fail("probe_distance must be a positive number of support radii");
  if (solver == SolverType::kMumps && !HasMumps())
    return fail(
        "solver mumps needs levgp built with MPI and MUMPS (CMake LEVGP_WITH_MPI=ON; Debian: "
        "apt-get install libmumps-dev libopenmpi-dev openmpi-bin)");
  std::string full_scale_error;
  if (!full_scale.IsValid(&full_scale_error)) return fail(full_scale_error);
  std::string vecchia_error;
  if (!vecchia.IsValid(&vecchia_error)) return fail("vecchia." + vecchia_error);
  return true;
}

}  // namespace levgp
