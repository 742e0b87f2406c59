// What every hyperparameter fit on a subsample needs (RobustStart's concentration steps and
// RobustFit's refits): the same kind of seeded sample of rows, and a radius cap taken from all of
// the data.
#ifndef LEVGP_SRC_OPTIM_SUBSAMPLE_H_
#define LEVGP_SRC_OPTIM_SUBSAMPLE_H_

#include <cstdint>
#include <vector>

#include <Eigen/Core>

#include "levgp/kernels/kernel.h"
#include "levgp/optim/hyperparameter_fit.h"

namespace levgp {
namespace internal {

/// `size` distinct rows of 0..n-1, drawn by a shuffle seeded with `seed`, sorted.
std::vector<int> SeededSubsample(int n, int size, std::uint64_t seed);

/// Rows `rows` of m.
Eigen::MatrixXd SelectRows(const Eigen::MatrixXd& m, const std::vector<int>& rows);

/// The radius a subsample likes holds n / size times more samples on all of the data: with the
/// default bounds (no max_support_radius yet) and a neighbour cap, caps a compact kernel's radius
/// by the neighbours it has among all of `inputs` (never below the kernel's current radius).
void CapRadiusByAllSamples(const Eigen::MatrixXd& inputs, const Kernel& kernel,
                           HyperparameterFit::Options* options);

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_SRC_OPTIM_SUBSAMPLE_H_
