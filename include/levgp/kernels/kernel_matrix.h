// The leveraged kernel matrix K(leverage, hyperparameters) of a training set, dense or sparse.
//
// K_ij = M(g_i, g_j) B_ij + w2 [i == j] with B_ij = k_psd(x_i, x_j). B depends on the
// hyperparameters only, so it is computed once per kernel and K is re-assembled cheaply for every
// new leverage. On the sparse path B lives on the lower-triangular pattern of a compact kernel,
// which is fixed while the support (radius and ARD scales) is.
//
// The full-scale approximation (Sang and Huang 2012) keeps a non-compact kernel's long range at
// sparse cost: B ~ Q + (B - Q) o T with Q = U U^T the low-rank part on m inducing points
// (U = B_nm L^-T, B_mm + jitter = L L^T) and T a compact Wendland taper. The tapered residual lives
// on the taper's sparse pattern like a compact kernel's B; U is kept beside it. Both stay
// structured under the smooth modulation, M_ij = q_i q_j + p_i p_j with q = cos(pi/2 g), p =
// sin(pi/2 g), so M o Q = [qU, pU][qU, pU]^T has rank 2m (docs/sparse_accuracy.md).
#ifndef LEVGP_KERNELS_KERNEL_MATRIX_H_
#define LEVGP_KERNELS_KERNEL_MATRIX_H_

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

#include "levgp/export.h"
#include "levgp/kernels/kernel.h"
#include "levgp/kernels/neighbour_search.h"
#include "levgp/kernels/sparse_matrix.h"

namespace levgp {

/// Row-major dense matrix: one point, or one row of a low-rank factor, per contiguous row.
using RowMajorMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

/// Shape of the full-scale approximation (KernelMatrix::Storage::kFullScale).
struct LEVGP_EXPORT FullScaleOptions {
  /// Inducing points m of the low-rank part (capped at n/2): the long range. 400 brought a smooth
  /// field (length scale 0.1 on the unit square) to within 3 % of the exact GP at n = 5,000.
  int inducing_points = 400;
  /// Mean number of neighbours inside the taper's support: the short range the low rank misses.
  double taper_neighbours = 50.0;
  /// Seed of the inducing points (a seeded random subset of the training inputs).
  std::uint64_t seed = 1;

  bool IsValid(std::string* error) const;
};

/// K_ij = M(g_i, g_j) B_ij + w2 [i == j] (Eqs. 1-2 applied to a base kernel): B once per kernel,
/// K re-assembled cheaply per leverage vector, on a dense matrix or a fixed sparse pattern.
class LEVGP_EXPORT KernelMatrix {
 public:
  enum class Storage {
    kDense,      ///< Full B.
    kSparse,     ///< B of a compact kernel on its pattern.
    kFullScale,  ///< Low rank U plus the tapered residual (B - U U^T) o T on the taper's pattern.
  };

  /// inputs: n x d training inputs (copied). kSparse needs a compact kernel, kFullScale a
  /// non-compact one.
  KernelMatrix(const Eigen::MatrixXd& inputs, Storage storage, int threads = 0,
               const FullScaleOptions& full_scale = FullScaleOptions());

  /// Recomputes B for a new kernel. On the sparse path the neighbour pattern is rebuilt only when
  /// the support changed, and *pattern_changed (optional) says whether the new pattern differs from
  /// the old one (a new symbolic analysis is then needed). Low level: throws std::invalid_argument
  /// for a non-compact kernel on sparse storage, and std::bad_alloc / std::length_error (more
  /// non-zeros than an int index holds) from the pattern; MarginalLikelihood::SetKernel checks and
  /// catches.
  void SetKernel(const Kernel& kernel, bool* pattern_changed = nullptr);

  /// Dense K (full symmetric n x n). Dense storage only.
  void AssembleDense(Modulation modulation, const Eigen::VectorXd& leverage,
                     Eigen::MatrixXd* K) const;
  /// Sparse lower-triangular K on the pattern of sparse_base(): with kFullScale, the sparse part
  /// M o ((B - Q) o T) + w2 I alone (the low rank is added by the factorisation).
  void AssembleSparse(Modulation modulation, const Eigen::VectorXd& leverage,
                      SparseMatrix* K) const;
  /// The diagonal of AssembleSparse's K, M(g_i, g_i) B_ii + w2, without assembling it.
  Eigen::VectorXd SparseDiagonal(Modulation modulation, const Eigen::VectorXd& leverage) const;

  Storage storage() const { return storage_; }
  int rows() const { return static_cast<int>(inputs_.rows()); }
  const Eigen::MatrixXd& inputs() const { return inputs_; }
  /// The inputs, one point per contiguous row, as Kernel::Evaluate reads them.
  const RowMajorMatrix& points() const { return points_; }
  const Kernel& kernel() const { return kernel_; }
  /// Full symmetric B (dense storage).
  const Eigen::MatrixXd& dense_base() const { return dense_base_; }
  /// Lower-triangular B, diagonal included (sparse storage); with kFullScale the tapered residual
  /// (B - Q) o T on the taper's pattern. After DeferSparseBase, built here on first use.
  const SparseMatrix& sparse_base() const {
    if (base_pending_) BuildDeferredBase();
    return sparse_base_;
  }
  /// kSparse: SetKernel no longer builds B; sparse_base() builds it on first use and SetKernel
  /// keeps it current from then on. For a factorisation that finds the pattern and computes B
  /// where K is assembled (MUMPS's ranks), so that this process never holds B unless one of its
  /// own passes asks for it. Until then SetKernel's *pattern_changed says whether the support
  /// changed (a changed support may leave the pattern as it was; a new analysis is then spent).
  void DeferSparseBase();
  /// Whether B is built (false while DeferSparseBase's B waits for its first use).
  bool sparse_base_built() const { return !base_pending_; }
  /// B_ij of any pair, whatever the storage (the approximated B with kFullScale): O(1), or O(m).
  double BaseEntry(int i, int j) const;
  /// B among `rows` (|rows| x |rows|, symmetric), equal to BaseEntry pair by pair. With kFullScale
  /// the low-rank part comes from one product of the gathered rows of U, and the kernel is
  /// evaluated only inside the taper's support: a local block of 200 samples costs a
  /// matrix product instead of 20,000 dot products of length m.
  void BaseBlock(const std::vector<int>& rows, Eigen::MatrixXd* block) const;

  /// kFullScale: U (n x m), with Q = U U^T.
  const RowMajorMatrix& low_rank() const { return low_rank_; }
  /// kFullScale: the taper T (a unit Wendland kernel with the base kernel's ARD scales).
  const Kernel& taper() const { return taper_; }
  /// kFullScale: rows of the inputs that are the inducing points.
  const std::vector<int>& inducing() const { return inducing_; }
  const FullScaleOptions& full_scale_options() const { return full_scale_; }
  /// kFullScale: the approximated B between the training points and `test` points (q x d):
  /// B_t = U u_t + (tapered residual), returned as u (m x q, so that U u is the low-rank part) and
  /// the tapered residual on the cross pattern (n x q). `search`, from TaperSearch() of this
  /// kernel, saves building a k-d tree per call; without it one is built.
  void FullScaleCross(const Eigen::MatrixXd& test, Eigen::MatrixXd* u, SparseMatrix* residual,
                      const RadiusSearch* search = nullptr) const;
  /// kFullScale: the training inputs in the taper's coordinates, indexed for FullScaleCross.
  RadiusSearch TaperSearch() const;
  /// Stored entries of the lower triangle (diagonal included): n(n+1)/2 when dense. Builds a
  /// deferred B.
  long long NonZeros() const;
  int threads() const { return threads_; }

 private:
  /// kFullScale part of SetKernel; returns whether the taper's pattern changed.
  bool SetFullScaleKernel(const Kernel& kernel);
  /// kSparse part of SetKernel: B's pattern (when the support changed or `rebuild`) and values
  /// for `kernel`; returns whether the pattern changed.
  bool SetSparseKernel(const Kernel& kernel, bool rebuild) const;
  void BuildDeferredBase() const;
  double DiagonalBase(int i) const;

  Eigen::MatrixXd inputs_;
  RowMajorMatrix points_;  ///< inputs_, one point per contiguous row (for Kernel::Evaluate).
  Storage storage_;
  int threads_;
  Kernel kernel_ = Kernel::SquaredExponential(1.0, 1.0, 0.0);
  bool has_kernel_ = false;
  Eigen::MatrixXd dense_base_;
  // Mutable for DeferSparseBase's build on first use, from const accessors.
  mutable SparseMatrix sparse_base_;
  mutable bool base_pending_ = false;
  FullScaleOptions full_scale_;
  std::vector<int> inducing_;
  Eigen::MatrixXd inducing_factor_;  ///< L of B_mm + jitter = L L^T (kFullScale).
  RowMajorMatrix low_rank_;          ///< U = B_nm L^-T (kFullScale).
  Kernel taper_ = Kernel::Wendland(1.0, 1.0, 0.0);
  bool has_taper_ = false;
};

}  // namespace levgp

#endif  // LEVGP_KERNELS_KERNEL_MATRIX_H_
