// The only file of levgp that includes cholmod.h.
#include "levgp/linalg/cholmod_cholesky.h"

#include <cholmod.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <mutex>
#include <stdexcept>
#include <string>
#include <vector>

#include "levgp/linalg/sparse_inverse_subset.h"

namespace levgp {
namespace {

// CHOLMOD's error handler has no user-data argument, so the message goes to the buffer of whichever
// CholmodCholesky is calling CHOLMOD on this thread (set by ErrorSink around every call).
thread_local std::string* tls_cholmod_message = nullptr;

// Installed as Common->error_handler: records, never prints, never throws (it is called from C).
void RecordCholmodError(int status, const char* /*file*/, int /*line*/,
                        const char* message) noexcept {
  std::string* sink = tls_cholmod_message;
  if (sink == nullptr) return;
  try {
    if (!sink->empty()) *sink += "; ";
    *sink += "CHOLMOD status " + std::to_string(status) + ": " + (message ? message : "");
  } catch (...) {
    // Out of memory while recording: drop the message, the status code still reports the failure.
  }
}

// Routes CHOLMOD messages of the calls in its scope into *message (cleared first).
class ErrorSink {
 public:
  explicit ErrorSink(std::string* message) : previous_(tls_cholmod_message) {
    message->clear();
    tls_cholmod_message = message;
  }
  ~ErrorSink() { tls_cholmod_message = previous_; }
  ErrorSink(const ErrorSink&) = delete;
  ErrorSink& operator=(const ErrorSink&) = delete;

 private:
  std::string* previous_;
};

int CholmodOrderingCode(CholmodCholesky::Ordering ordering) {
  switch (ordering) {
    case CholmodCholesky::Ordering::kMetis:
      return CHOLMOD_METIS;
    case CholmodCholesky::Ordering::kNestedDissection:
      return CHOLMOD_NESDIS;
    default:
      return CHOLMOD_AMD;
  }
}

const char* CholmodOrderingName(int code) {
  switch (code) {
    case CHOLMOD_NATURAL:
      return "natural";
    case CHOLMOD_GIVEN:
      return "given";
    case CHOLMOD_AMD:
      return "amd";
    case CHOLMOD_METIS:
      return "metis";
    case CHOLMOD_NESDIS:
      return "nesdis";
    case CHOLMOD_COLAMD:
      return "colamd";
    case CHOLMOD_POSTORDERED:
      return "postordered";
    default:
      return "unknown";
  }
}

// Zero-copy view of a compressed Eigen lower triangle as a symmetric (stype = -1) cholmod_sparse.
// CHOLMOD only reads it; the const_casts never lead to a write.
cholmod_sparse LowerTriangleView(const SparseMatrix& lower) {
  cholmod_sparse view;
  std::memset(&view, 0, sizeof(view));
  view.nrow = static_cast<size_t>(lower.rows());
  view.ncol = static_cast<size_t>(lower.cols());
  view.nzmax = static_cast<size_t>(lower.nonZeros());
  view.p = const_cast<int*>(lower.outerIndexPtr());
  view.i = const_cast<int*>(lower.innerIndexPtr());
  view.nz = nullptr;
  view.x = const_cast<double*>(lower.valuePtr());
  view.z = nullptr;
  view.stype = -1;
  view.itype = CHOLMOD_INT;
  view.xtype = CHOLMOD_REAL;
  view.dtype = CHOLMOD_DOUBLE;
  view.sorted = 1;
  view.packed = 1;
  return view;
}

cholmod_dense DenseView(const Eigen::MatrixXd& matrix) {
  cholmod_dense view;
  std::memset(&view, 0, sizeof(view));
  view.nrow = static_cast<size_t>(matrix.rows());
  view.ncol = static_cast<size_t>(matrix.cols());
  view.nzmax = view.nrow * view.ncol;
  view.d = view.nrow;
  view.x = const_cast<double*>(matrix.data());
  view.z = nullptr;
  view.xtype = CHOLMOD_REAL;
  view.dtype = CHOLMOD_DOUBLE;
  return view;
}

bool SamePattern(const SparseMatrix& a, const SparseMatrix& b) {
  if (a.rows() != b.rows() || a.cols() != b.cols() || a.nonZeros() != b.nonZeros()) return false;
  return std::equal(a.outerIndexPtr(), a.outerIndexPtr() + a.outerSize() + 1, b.outerIndexPtr()) &&
         std::equal(a.innerIndexPtr(), a.innerIndexPtr() + a.nonZeros(), b.innerIndexPtr());
}

}  // namespace

struct CholmodCholesky::Impl {
  explicit Impl(Ordering ordering) : requested_ordering(ordering) {
    cholmod_start(&common);
    common.print = 0;  // Never print; messages go through the error handler instead.
    common.error_handler = &RecordCholmodError;
    common.supernodal = CHOLMOD_SUPERNODAL;
  }

  ~Impl() {
    ErrorSink sink(&message);
    cholmod_free_dense(&solution, &common);
    cholmod_free_dense(&workspace_y, &common);
    cholmod_free_dense(&workspace_e, &common);
    cholmod_free_factor(&factor, &common);
    cholmod_finish(&common);
  }

  // Everything below touches `common`, so one call at a time (Solve and friends are const but not
  // free of side effects on CHOLMOD's workspace).
  mutable std::mutex mutex;
  const Ordering requested_ordering;
  mutable cholmod_common common;
  cholmod_factor* factor = nullptr;  // Symbolic after AnalyzePattern, numeric after Factorize.
  // cholmod_solve2's reusable solution and workspace.
  mutable cholmod_dense* solution = nullptr;
  mutable cholmod_dense* workspace_y = nullptr;
  mutable cholmod_dense* workspace_e = nullptr;
  SparseMatrix pattern;     // The analysed lower triangle (its index arrays matter).
  bool factorized = false;  // The last Factorize succeeded.
  FactorizationStats stats;
  mutable std::string message;  // Filled by RecordCholmodError.
};

const char* CholmodCholesky::ToString(Ordering ordering) {
  return CholmodOrderingName(CholmodOrderingCode(ordering));
}

CholmodCholesky::CholmodCholesky() : CholmodCholesky(Ordering::kMetis) {}

CholmodCholesky::CholmodCholesky(Ordering ordering) : impl_(std::make_unique<Impl>(ordering)) {}

CholmodCholesky::~CholmodCholesky() = default;

bool CholmodCholesky::AnalyzePattern(const SparseMatrix& lower, std::string* error) {
  Impl& impl = *impl_;
  std::lock_guard<std::mutex> lock(impl.mutex);
  ErrorSink sink(&impl.message);
  cholmod_free_factor(&impl.factor, &impl.common);
  impl.factorized = false;
  if (lower.rows() != lower.cols()) {
    if (error) *error = "CholmodCholesky: the matrix is not square";
    return false;
  }
  impl.pattern = lower;
  impl.pattern.makeCompressed();
  cholmod_sparse view = LowerTriangleView(impl.pattern);

  cholmod_common& common = impl.common;
  common.nmethods = 1;
  common.method[0].ordering = CholmodOrderingCode(impl.requested_ordering);
  common.postorder = 1;
  impl.factor = cholmod_analyze(&view, &common);
  if (impl.factor == nullptr && common.method[0].ordering != CHOLMOD_AMD) {
    // METIS (and NESDIS, built on it) may be compiled out of CHOLMOD; AMD always exists.
    const std::string first_message = impl.message;
    common.method[0].ordering = CHOLMOD_AMD;
    common.status = CHOLMOD_OK;
    impl.message.clear();
    impl.factor = cholmod_analyze(&view, &common);
    if (impl.factor == nullptr) impl.message = first_message + "; AMD fallback: " + impl.message;
  }
  if (impl.factor == nullptr) {
    if (error) *error = "CHOLMOD symbolic analysis failed: " + impl.message;
    impl.pattern.resize(0, 0);
    return false;
  }
  impl.stats.ordering = CholmodOrderingName(common.method[common.selected].ordering);
  impl.stats.nnz_factor = static_cast<long long>(common.lnz);
  impl.stats.flops = common.fl;
  ++impl.stats.analyses;
  return true;
}

bool CholmodCholesky::Factorize(const SparseMatrix& lower, std::string* error) {
  Impl& impl = *impl_;
  std::lock_guard<std::mutex> lock(impl.mutex);
  ErrorSink sink(&impl.message);
  impl.factorized = false;
  if (impl.factor == nullptr) {
    if (error) *error = "CholmodCholesky: Factorize called before a successful AnalyzePattern";
    return false;
  }
  // Factorize must see the analysed pattern; an uncompressed input is compressed into a copy.
  SparseMatrix compressed;
  const SparseMatrix* input = &lower;
  if (!lower.isCompressed()) {
    compressed = lower;
    compressed.makeCompressed();
    input = &compressed;
  }
  if (!SamePattern(*input, impl.pattern)) {
    if (error) {
      *error = "CholmodCholesky: the pattern differs from the analysed one (call AnalyzePattern)";
    }
    return false;
  }
  cholmod_sparse view = LowerTriangleView(*input);
  cholmod_common& common = impl.common;
  common.status = CHOLMOD_OK;
  const int ok = cholmod_factorize(&view, impl.factor, &common);
  ++impl.stats.factorizations;
  const int n = static_cast<int>(impl.factor->n);
  const int minor = static_cast<int>(impl.factor->minor);
  if (common.status == CHOLMOD_NOT_POSDEF || minor < n) {
    if (error) {
      // L->minor counts in the fill-reducing ordering; name the input's column too.
      const int* perm = static_cast<const int*>(impl.factor->Perm);
      const int column = (perm != nullptr && minor >= 0 && minor < n) ? perm[minor] : minor;
      *error = "kernel matrix is not positive definite (column " + std::to_string(column) +
               ", pivot " + std::to_string(minor) + " of " + std::to_string(n) +
               " in the CHOLMOD ordering)";
    }
    return false;
  }
  if (!ok || common.status < CHOLMOD_OK) {
    if (error) *error = "CHOLMOD numeric factorisation failed: " + impl.message;
    return false;
  }
  impl.factorized = true;
  return true;
}

Eigen::MatrixXd CholmodCholesky::Solve(const Eigen::MatrixXd& rhs) const {
  Impl& impl = *impl_;
  std::lock_guard<std::mutex> lock(impl.mutex);
  if (impl.factor == nullptr || rhs.rows() != static_cast<Eigen::Index>(impl.factor->n)) {
    throw std::invalid_argument("CholmodCholesky::Solve: right-hand side has the wrong size");
  }
  if (!impl.factorized) {
    return Eigen::MatrixXd::Constant(rhs.rows(), rhs.cols(),
                                     std::numeric_limits<double>::quiet_NaN());
  }
  if (rhs.cols() == 0 || rhs.rows() == 0) return Eigen::MatrixXd(rhs.rows(), rhs.cols());
  ErrorSink sink(&impl.message);
  cholmod_dense b = DenseView(rhs);
  const int ok = cholmod_solve2(CHOLMOD_A, impl.factor, &b, nullptr, &impl.solution, nullptr,
                                &impl.workspace_y, &impl.workspace_e, &impl.common);
  if (!ok || impl.solution == nullptr) {
    return Eigen::MatrixXd::Constant(rhs.rows(), rhs.cols(),
                                     std::numeric_limits<double>::quiet_NaN());
  }
  const Eigen::OuterStride<> stride(static_cast<Eigen::Index>(impl.solution->d));
  return Eigen::Map<const Eigen::MatrixXd, 0, Eigen::OuterStride<>>(
      static_cast<const double*>(impl.solution->x), rhs.rows(), rhs.cols(), stride);
}

double CholmodCholesky::LogDeterminant() const {
  const Impl& impl = *impl_;
  std::lock_guard<std::mutex> lock(impl.mutex);
  if (!impl.factorized) return std::numeric_limits<double>::quiet_NaN();
  const cholmod_factor& L = *impl.factor;
  const double* x = static_cast<const double*>(L.x);
  double log_det = 0.0;
  if (L.is_super) {
    // Supernode s holds columns super[s]..super[s+1]-1 as a dense column-major block with
    // pi[s+1]-pi[s] rows starting at x[px[s]]; its diagonal is the top square.
    const int* super = static_cast<const int*>(L.super);
    const int* pi = static_cast<const int*>(L.pi);
    const int* px = static_cast<const int*>(L.px);
    for (size_t s = 0; s < L.nsuper; ++s) {
      const int columns = super[s + 1] - super[s];
      const int rows = pi[s + 1] - pi[s];
      const double* block = x + px[s];
      for (int j = 0; j < columns; ++j) log_det += std::log(block[j * rows + j]);
    }
    return 2.0 * log_det;
  }
  // Simplicial: diagonal stored first in each column; LL' gives L_jj, LDL' gives D_j.
  const int* p = static_cast<const int*>(L.p);
  for (size_t j = 0; j < L.n; ++j) log_det += std::log(x[p[j]]);
  return L.is_ll ? 2.0 * log_det : log_det;
}

SparseMatrix CholmodCholesky::SparseInverseSubset() const {
  const Impl& impl = *impl_;
  SparseMatrix unit_lower;
  Eigen::VectorXd diagonal;
  std::vector<int> inverse_permutation;
  {
    std::lock_guard<std::mutex> lock(impl.mutex);
    if (!impl.factorized) {
      SparseMatrix failed = impl.pattern;
      std::fill(failed.valuePtr(), failed.valuePtr() + failed.nonZeros(),
                std::numeric_limits<double>::quiet_NaN());
      return failed;
    }
    ErrorSink sink(&impl.message);
    cholmod_common* common = &impl.common;
    // A simplicial LDL' copy (unit L, diagonal D) of the supernodal factor; its pattern is the
    // supernodal one, zeros of relaxed amalgamation included, which is still closed under the
    // elimination tree (merged supernodes are a parent and its children).
    cholmod_factor* ldl = cholmod_copy_factor(impl.factor, common);
    if (ldl == nullptr ||
        !cholmod_change_factor(CHOLMOD_REAL, /*to_ll=*/0, /*to_super=*/0, /*to_packed=*/1,
                               /*to_monotonic=*/1, ldl, common)) {
      cholmod_free_factor(&ldl, common);
      throw std::runtime_error("CholmodCholesky::SparseInverseSubset: " + impl.message);
    }
    const int n = static_cast<int>(ldl->n);
    const int* p = static_cast<const int*>(ldl->p);
    const int* i = static_cast<const int*>(ldl->i);
    const double* x = static_cast<const double*>(ldl->x);
    const int nnz = p[n];
    unit_lower.resize(n, n);
    unit_lower.resizeNonZeros(nnz);
    std::copy(p, p + n + 1, unit_lower.outerIndexPtr());
    std::copy(i, i + nnz, unit_lower.innerIndexPtr());
    std::copy(x, x + nnz, unit_lower.valuePtr());
    diagonal.resize(n);
    for (int j = 0; j < n; ++j) {
      diagonal[j] = x[p[j]];
      unit_lower.valuePtr()[p[j]] = 1.0;
    }
    const int* perm = static_cast<const int*>(impl.factor->Perm);
    inverse_permutation.resize(n);
    for (int k = 0; k < n; ++k) inverse_permutation[perm != nullptr ? perm[k] : k] = k;
    cholmod_free_factor(&ldl, common);
  }

  // Z = (P K P^T)^-1 on the pattern of L, then K^-1(r, c) = Z(pinv[r], pinv[c]); the pattern of L
  // contains the permuted pattern of K, so every lookup hits.
  const SparseMatrix z = TakahashiInverseSubset(unit_lower, diagonal);
  SparseMatrix subset = impl.pattern;
  const int* z_outer = z.outerIndexPtr();
  const int* z_inner = z.innerIndexPtr();
  const double* z_values = z.valuePtr();
  for (int c = 0; c < subset.outerSize(); ++c) {
    for (SparseMatrix::InnerIterator it(subset, c); it; ++it) {
      const int a = inverse_permutation[it.row()];
      const int b = inverse_permutation[c];
      const int column = std::min(a, b);
      const int row = std::max(a, b);
      const int* first = z_inner + z_outer[column];
      const int* last = z_inner + z_outer[column + 1];
      const int* found = std::lower_bound(first, last, row);
      it.valueRef() = (found != last && *found == row) ? z_values[found - z_inner]
                                                       : std::numeric_limits<double>::quiet_NaN();
    }
  }
  return subset;
}

const FactorizationStats& CholmodCholesky::stats() const { return impl_->stats; }

}  // namespace levgp
