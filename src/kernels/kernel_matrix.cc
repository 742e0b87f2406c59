#include "levgp/kernels/kernel_matrix.h"

#include <stdexcept>

#include "kernels/parallel.h"
#include "levgp/kernels/neighbor_search.h"

namespace levgp {
namespace {

bool SameSupport(const Kernel& a, const Kernel& b) {
  return a.type() == b.type() && a.support_radius() == b.support_radius() &&
         a.input_scales() == b.input_scales();
}

bool SamePattern(const SparseMatrix& a, const SparseMatrix& b) {
  if (a.rows() != b.rows() || a.nonZeros() != b.nonZeros()) return false;
  for (int j = 0; j <= a.outerSize(); ++j)
    if (a.outerIndexPtr()[j] != b.outerIndexPtr()[j]) return false;
  for (long long k = 0; k < a.nonZeros(); ++k)
    if (a.innerIndexPtr()[k] != b.innerIndexPtr()[k]) return false;
  return true;
}

}  // namespace

KernelMatrix::KernelMatrix(const Eigen::MatrixXd& inputs, Storage storage, int threads)
    : inputs_(inputs), storage_(storage), threads_(threads) {}

long long KernelMatrix::NonZeros() const {
  if (storage_ == Storage::kSparse) return sparse_base_.nonZeros();
  const long long n = inputs_.rows();
  return n * (n + 1) / 2;
}

void KernelMatrix::SetKernel(const Kernel& kernel, bool* pattern_changed) {
  const int n = rows();
  const int d = static_cast<int>(inputs_.cols());
  // Row-major copy so that each point's coordinates are contiguous for Kernel::Evaluate.
  const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> points = inputs_;
  const int threads = internal::ThreadCount(
      threads_, 20.0 * (storage_ == Storage::kDense ? 0.5 * n * n : NonZeros()));
  bool changed = false;
  if (storage_ == Storage::kDense) {
    dense_base_.resize(n, n);
#pragma omp parallel for schedule(dynamic, 16) num_threads(threads) if (threads > 1)
    for (int j = 0; j < n; ++j) {
      for (int i = j; i < n; ++i) {
        const double value = kernel.Evaluate(points.row(i).data(), points.row(j).data(), d);
        dense_base_(i, j) = value;
        dense_base_(j, i) = value;
      }
    }
    changed = !has_kernel_;
  } else {
    if (!kernel.IsCompact()) throw std::invalid_argument("sparse kernel matrix needs a compact kernel");
    if (!has_kernel_ || !SameSupport(kernel, kernel_)) {
      // The pattern is searched in scaled coordinates, where the support is a ball of the radius.
      Eigen::MatrixXd scaled = inputs_;
      for (size_t c = 0; c < kernel.input_scales().size(); ++c)
        scaled.col(c) /= kernel.input_scales()[c];
      SparseMatrix pattern = NeighborPattern(scaled, kernel.support_radius(), threads_);
      changed = !has_kernel_ || !SamePattern(pattern, sparse_base_);
      sparse_base_ = std::move(pattern);
    }
    const int* outer = sparse_base_.outerIndexPtr();
    const int* inner = sparse_base_.innerIndexPtr();
    double* values = sparse_base_.valuePtr();
#pragma omp parallel for schedule(dynamic, 64) num_threads(threads) if (threads > 1)
    for (int j = 0; j < n; ++j) {
      for (int k = outer[j]; k < outer[j + 1]; ++k)
        values[k] = kernel.Evaluate(points.row(inner[k]).data(), points.row(j).data(), d);
    }
  }
  kernel_ = kernel;
  has_kernel_ = true;
  if (pattern_changed) *pattern_changed = changed;
}

void KernelMatrix::AssembleDense(Modulation modulation, const Eigen::VectorXd& leverage,
                                 Eigen::MatrixXd* K) const {
  const int n = rows();
  K->resize(n, n);
  const int threads = internal::ThreadCount(threads_, 10.0 * n * n);
  const ModulationTable table(modulation, leverage);
#pragma omp parallel for schedule(static) num_threads(threads) if (threads > 1)
  for (int j = 0; j < n; ++j) {
    for (int i = 0; i < n; ++i) (*K)(i, j) = table.Value(i, j) * dense_base_(i, j);
    (*K)(j, j) += kernel_.noise_variance();
  }
}

void KernelMatrix::AssembleSparse(Modulation modulation, const Eigen::VectorXd& leverage,
                                  SparseMatrix* K) const {
  const int n = rows();
  if (K->rows() != n || K->nonZeros() != sparse_base_.nonZeros()) *K = sparse_base_;
  const int* outer = sparse_base_.outerIndexPtr();
  const int* inner = sparse_base_.innerIndexPtr();
  const double* base = sparse_base_.valuePtr();
  double* values = K->valuePtr();
  const int threads = internal::ThreadCount(threads_, 10.0 * NonZeros());
  const ModulationTable table(modulation, leverage);
#pragma omp parallel for schedule(static) num_threads(threads) if (threads > 1)
  for (int j = 0; j < n; ++j) {
    for (int k = outer[j]; k < outer[j + 1]; ++k) {
      const int i = inner[k];
      values[k] = table.Value(i, j) * base[k];
      if (i == j) values[k] += kernel_.noise_variance();
    }
  }
}

}  // namespace levgp
