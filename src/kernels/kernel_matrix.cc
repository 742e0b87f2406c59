#include "levgp/kernels/kernel_matrix.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <random>
#include <stdexcept>

#include "kernels/blas.h"
#include "kernels/parallel.h"
#include "levgp/kernels/neighbour_search.h"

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

// A seeded subset of `count` of n rows, sorted (partial Fisher-Yates on a fixed engine, so it does
// not depend on the standard library's distributions).
std::vector<int> SeededRows(int n, int count, std::uint64_t seed) {
  std::vector<int> rows(n);
  for (int i = 0; i < n; ++i) rows[i] = i;
  std::mt19937_64 engine(seed * 0x9E3779B97F4A7C15ULL + 0x51ED270B27ULL);
  for (int k = 0; k < count; ++k) {
    const int pick = k + static_cast<int>(engine() % static_cast<std::uint64_t>(n - k));
    std::swap(rows[k], rows[pick]);
  }
  rows.resize(count);
  std::sort(rows.begin(), rows.end());
  return rows;
}

// Radius whose ball holds about `neighbours` points on average: the median over up to 256 seeded
// points of the distance to their neighbours-th nearest other point (brute force, O(256 n d)).
double RadiusForMeanNeighbours(const Eigen::MatrixXd& scaled, double neighbours) {
  const int n = static_cast<int>(scaled.rows());
  const int k = std::max(1, std::min(n - 1, static_cast<int>(std::lround(neighbours))));
  const std::vector<int> probes = SeededRows(n, std::min(n, 256), 7);
  std::vector<double> radii;
  std::vector<double> distances(n);
  for (int a : probes) {
    for (int b = 0; b < n; ++b) distances[b] = (scaled.row(a) - scaled.row(b)).squaredNorm();
    // Index k counts the point itself at 0.
    std::nth_element(distances.begin(), distances.begin() + k, distances.end());
    radii.push_back(std::sqrt(distances[k]));
  }
  std::nth_element(radii.begin(), radii.begin() + radii.size() / 2, radii.end());
  const double radius = radii[radii.size() / 2];
  // Slightly beyond the k-th distance, so that the k-th neighbour is inside (strict support).
  return radius > 0.0 ? radius * (1.0 + 1e-9) : 1e-300;
}

}  // namespace

bool FullScaleOptions::IsValid(std::string* error) const {
  if (inducing_points < 1) {
    if (error) *error = "full_scale.inducing_points must be at least 1";
    return false;
  }
  if (!(taper_neighbours >= 1.0 && std::isfinite(taper_neighbours))) {
    if (error) *error = "full_scale.taper_neighbours must be a finite number >= 1";
    return false;
  }
  return true;
}

KernelMatrix::KernelMatrix(const Eigen::MatrixXd& inputs, Storage storage, int threads,
                           const FullScaleOptions& full_scale)
    : inputs_(inputs),
      points_(inputs),
      storage_(storage),
      threads_(threads),
      full_scale_(full_scale) {}

double KernelMatrix::BaseEntry(int i, int j) const {
  const int d = static_cast<int>(points_.cols());
  if (storage_ == Storage::kDense) return dense_base_(i, j);
  if (storage_ == Storage::kSparse)
    return kernel_.Evaluate(points_.row(i).data(), points_.row(j).data(), d);
  const double q = low_rank_.row(i).dot(low_rank_.row(j));
  const double t = i == j ? 1.0 : taper_.Evaluate(points_.row(i).data(), points_.row(j).data(), d);
  if (t == 0.0) return q;
  return q + (kernel_.Evaluate(points_.row(i).data(), points_.row(j).data(), d) - q) * t;
}

void KernelMatrix::BaseBlock(const std::vector<int>& rows, Eigen::MatrixXd* block) const {
  const int s = static_cast<int>(rows.size());
  const int d = static_cast<int>(points_.cols());
  block->resize(s, s);
  if (storage_ == Storage::kDense) {
    for (int q = 0; q < s; ++q)
      for (int p = 0; p < s; ++p) (*block)(p, q) = dense_base_(rows[p], rows[q]);
    return;
  }
  if (storage_ == Storage::kSparse) {
    for (int q = 0; q < s; ++q) {
      for (int p = q; p < s; ++p) {
        (*block)(p, q) = (*block)(q, p) =
            kernel_.Evaluate(points_.row(rows[p]).data(), points_.row(rows[q]).data(), d);
      }
    }
    return;
  }
  RowMajorMatrix u(s, low_rank_.cols());
  for (int p = 0; p < s; ++p) u.row(p) = low_rank_.row(rows[p]);
  block->noalias() = u * u.transpose();
  for (int q = 0; q < s; ++q) {
    const double* x = points_.row(rows[q]).data();
    for (int p = q; p < s; ++p) {
      const double* z = points_.row(rows[p]).data();
      const double t = p == q ? 1.0 : taper_.Evaluate(x, z, d);
      double value = (*block)(p, q);
      if (t != 0.0) value += (kernel_.Evaluate(x, z, d) - value) * t;
      (*block)(p, q) = (*block)(q, p) = value;
    }
  }
}

RadiusSearch KernelMatrix::TaperSearch() const {
  if (storage_ != Storage::kFullScale)
    throw std::invalid_argument("TaperSearch needs full-scale storage");
  return RadiusSearch(ScaledInputs(inputs_, kernel_));
}

void KernelMatrix::FullScaleCross(const Eigen::MatrixXd& test, Eigen::MatrixXd* u,
                                  SparseMatrix* residual, const RadiusSearch* search) const {
  if (storage_ != Storage::kFullScale)
    throw std::invalid_argument("FullScaleCross needs full-scale storage");
  const int d = static_cast<int>(points_.cols());
  const int q = static_cast<int>(test.rows());
  const int m = static_cast<int>(inducing_.size());
  const RowMajorMatrix test_points = test;
  const int threads = internal::ThreadCount(threads_, 20.0 * m * q);
  Eigen::MatrixXd cross(m, q);
#pragma omp parallel for schedule(static) num_threads(threads) if (threads > 1)
  for (int c = 0; c < q; ++c)
    for (int a = 0; a < m; ++a)
      cross(a, c) =
          kernel_.Evaluate(points_.row(inducing_[a]).data(), test_points.row(c).data(), d);
  internal::SolveLowerOnTheLeft(inducing_factor_, &cross);
  *u = std::move(cross);
  *residual =
      search ? search->Cross(ScaledInputs(test, kernel_), taper_.support_radius(), threads_)
             : CrossNeighbourPattern(ScaledInputs(inputs_, kernel_), ScaledInputs(test, kernel_),
                                     taper_.support_radius(), threads_);
  const int* outer = residual->outerIndexPtr();
  const int* inner = residual->innerIndexPtr();
  double* values = residual->valuePtr();
#pragma omp parallel for schedule(dynamic, 64) num_threads(threads) if (threads > 1)
  for (int c = 0; c < q; ++c) {
    for (int k = outer[c]; k < outer[c + 1]; ++k) {
      const int j = inner[k];
      const double* x = points_.row(j).data();
      const double* t = test_points.row(c).data();
      const double low = low_rank_.row(j).dot(u->col(c));
      values[k] = (kernel_.Evaluate(x, t, d) - low) * taper_.Evaluate(x, t, d);
    }
  }
}

long long KernelMatrix::NonZeros() const {
  if (storage_ != Storage::kDense) return sparse_base().nonZeros();
  const long long n = inputs_.rows();
  return n * (n + 1) / 2;
}

void KernelMatrix::DeferSparseBase() {
  if (storage_ != Storage::kSparse) return;
  if (!has_kernel_) base_pending_ = true;
}

void KernelMatrix::BuildDeferredBase() const {
  base_pending_ = false;
  SetSparseKernel(kernel_, true);
}

bool KernelMatrix::SetSparseKernel(const Kernel& kernel, bool rebuild) const {
  if (!kernel.IsCompact())
    throw std::invalid_argument("sparse kernel matrix needs a compact kernel");
  const int n = rows();
  const int d = static_cast<int>(inputs_.cols());
  bool changed = false;
  if (rebuild || !has_kernel_ || !SameSupport(kernel, kernel_)) {
    // The pattern is searched in scaled coordinates, where the support is a ball of the radius.
    SparseMatrix pattern =
        NeighbourPattern(ScaledInputs(inputs_, kernel), kernel.support_radius(), threads_);
    changed = rebuild || !has_kernel_ || !SamePattern(pattern, sparse_base_);
    sparse_base_ = std::move(pattern);
  }
  const int threads = internal::ThreadCount(threads_, 20.0 * sparse_base_.nonZeros());
  const int* outer = sparse_base_.outerIndexPtr();
  const int* inner = sparse_base_.innerIndexPtr();
  double* values = sparse_base_.valuePtr();
#pragma omp parallel for schedule(dynamic, 64) num_threads(threads) if (threads > 1)
  for (int j = 0; j < n; ++j) {
    for (int k = outer[j]; k < outer[j + 1]; ++k)
      values[k] = kernel.Evaluate(points_.row(inner[k]).data(), points_.row(j).data(), d);
  }
  return changed;
}

void KernelMatrix::SetKernel(const Kernel& kernel, bool* pattern_changed) {
  const int n = rows();
  const int d = static_cast<int>(inputs_.cols());
  bool changed = false;
  if (storage_ == Storage::kDense) {
    dense_base_.resize(n, n);
    const int threads = internal::ThreadCount(threads_, 20.0 * 0.5 * n * n);
#pragma omp parallel for schedule(dynamic, 16) num_threads(threads) if (threads > 1)
    for (int j = 0; j < n; ++j) {
      for (int i = j; i < n; ++i) {
        const double value = kernel.Evaluate(points_.row(i).data(), points_.row(j).data(), d);
        dense_base_(i, j) = value;
        dense_base_(j, i) = value;
      }
    }
    changed = !has_kernel_;
  } else if (storage_ == Storage::kFullScale) {
    changed = SetFullScaleKernel(kernel);
  } else if (base_pending_) {
    if (!kernel.IsCompact())
      throw std::invalid_argument("sparse kernel matrix needs a compact kernel");
    changed = !has_kernel_ || !SameSupport(kernel, kernel_);
  } else {
    changed = SetSparseKernel(kernel, false);
  }
  kernel_ = kernel;
  has_kernel_ = true;
  if (pattern_changed) *pattern_changed = changed;
}

bool KernelMatrix::SetFullScaleKernel(const Kernel& kernel) {
  if (kernel.IsCompact())
    throw std::invalid_argument("the full-scale approximation needs a non-compact base kernel");
  // The robust start sets the same kernel before every residual pass; U costs n m^2.
  if (has_kernel_ && kernel.type() == kernel_.type() &&
      kernel.LogHyperparameters() == kernel_.LogHyperparameters() &&
      kernel.input_scales() == kernel_.input_scales()) {
    return false;
  }
  const int n = rows();
  const int d = static_cast<int>(inputs_.cols());
  bool changed = false;
  if (inducing_.empty()) {
    const int m = std::max(1, std::min(full_scale_.inducing_points, n / 2));
    inducing_ = SeededRows(n, std::min(m, n), full_scale_.seed);
  }
  const int m = static_cast<int>(inducing_.size());
  // The taper's support follows the data and the ARD scales only, so a new signal variance or
  // length scale keeps the pattern (and CHOLMOD's analysis).
  if (!has_taper_ || taper_.input_scales() != kernel.input_scales()) {
    const Eigen::MatrixXd scaled = ScaledInputs(inputs_, kernel);
    const double radius = RadiusForMeanNeighbours(scaled, full_scale_.taper_neighbours);
    taper_ = Kernel::Wendland(1.0, radius, 0.0, 1);
    taper_.set_input_scales(kernel.input_scales());
    SparseMatrix pattern = NeighbourPattern(scaled, radius, threads_);
    changed = !has_taper_ || !SamePattern(pattern, sparse_base_);
    sparse_base_ = std::move(pattern);
    has_taper_ = true;
  }
  // B_mm + jitter = L L^T; the jitter (relative to the signal variance) keeps L well defined when
  // inducing points nearly coincide at a long length scale.
  Eigen::MatrixXd inducing_base(m, m);
  for (int a = 0; a < m; ++a)
    for (int b = 0; b <= a; ++b)
      inducing_base(a, b) = inducing_base(b, a) =
          kernel.Evaluate(points_.row(inducing_[a]).data(), points_.row(inducing_[b]).data(), d);
  Eigen::LLT<Eigen::MatrixXd> llt;
  for (double jitter = 1e-8;; jitter *= 10.0) {
    Eigen::MatrixXd shifted = inducing_base;
    shifted.diagonal().array() += jitter * kernel.signal_variance();
    llt.compute(shifted);
    if (llt.info() == Eigen::Success || jitter > 1e-2) break;
  }
  if (llt.info() != Eigen::Success)
    throw std::runtime_error("the inducing points' kernel matrix is not positive definite");
  inducing_factor_ = llt.matrixL();
  const int threads = internal::ThreadCount(threads_, 20.0 * n * m);
  Eigen::MatrixXd cross(n, m);
#pragma omp parallel for schedule(static) num_threads(threads) if (threads > 1)
  for (int i = 0; i < n; ++i)
    for (int a = 0; a < m; ++a)
      cross(i, a) = kernel.Evaluate(points_.row(i).data(), points_.row(inducing_[a]).data(), d);
  // U = B_nm L^-T, i.e. U L^T = B_nm.
  internal::SolveLowerOnTheRight(inducing_factor_, /*transpose=*/true, &cross);
  low_rank_ = cross;
  cross.resize(0, 0);
  const int* outer = sparse_base_.outerIndexPtr();
  const int* inner = sparse_base_.innerIndexPtr();
  double* values = sparse_base_.valuePtr();
  const int entry_threads = internal::ThreadCount(threads_, (20.0 + m) * NonZeros());
#pragma omp parallel for schedule(dynamic, 64) num_threads(entry_threads) if (entry_threads > 1)
  for (int j = 0; j < n; ++j) {
    for (int k = outer[j]; k < outer[j + 1]; ++k) {
      const int i = inner[k];
      const double* x = points_.row(i).data();
      const double* y = points_.row(j).data();
      const double residual = kernel.Evaluate(x, y, d) - low_rank_.row(i).dot(low_rank_.row(j));
      // The residual's diagonal is >= 0 in exact arithmetic; rounding may not keep it so.
      values[k] = i == j ? std::max(0.0, residual) : residual * taper_.Evaluate(x, y, d);
    }
  }
  return changed;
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
  if (K->rows() != n || K->nonZeros() != sparse_base().nonZeros()) *K = sparse_base();
  const int* outer = sparse_base().outerIndexPtr();
  const int* inner = sparse_base().innerIndexPtr();
  const double* base = sparse_base().valuePtr();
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

// B_ii of the sparse part: k(x_i, x_i) itself on kSparse (what B holds, without needing B), the
// stored tapered residual on kFullScale.
double KernelMatrix::DiagonalBase(int i) const {
  if (storage_ == Storage::kSparse) {
    const int d = static_cast<int>(points_.cols());
    return kernel_.Evaluate(points_.row(i).data(), points_.row(i).data(), d);
  }
  return sparse_base_.coeff(i, i);
}

Eigen::VectorXd KernelMatrix::SparseDiagonal(Modulation modulation,
                                             const Eigen::VectorXd& leverage) const {
  const ModulationTable table(modulation, leverage);
  Eigen::VectorXd diagonal(rows());
  for (int i = 0; i < rows(); ++i)
    diagonal[i] = table.Value(i, i) * DiagonalBase(i) + kernel_.noise_variance();
  return diagonal;
}

}  // namespace levgp
