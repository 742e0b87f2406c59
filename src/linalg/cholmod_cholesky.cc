// The only file of levgp that includes cholmod.h.
#include "levgp/linalg/cholmod_cholesky.h"

#include <cholmod.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <cstring>
#include <functional>
#include <limits>
#include <mutex>
#include <stdexcept>
#include <string>
#include <vector>

#include "kernels/blas.h"
#include "kernels/parallel.h"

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

// Index arrays of a numeric supernodal factor. Supernode s holds columns super[s]..super[s+1]-1 as
// a dense column-major block of rows ls[pi[s]..pi[s+1]) (its own columns first, then the rows
// below, sorted) at x[px[s]].
struct SupernodalLayout {
  explicit SupernodalLayout(const cholmod_factor& L)
      : nsuper(static_cast<int>(L.nsuper)),
        super(static_cast<const int*>(L.super)),
        pi(static_cast<const int*>(L.pi)),
        px(static_cast<const int*>(L.px)),
        ls(static_cast<const int*>(L.s)),
        supernode_of(L.n) {
    for (int s = 0; s < nsuper; ++s)
      for (int j = super[s]; j < super[s + 1]; ++j) supernode_of[j] = s;
  }

  // Address of entry (row, column), row >= column, of a value array in this layout; null if the
  // entry is not in the pattern.
  template <typename Values>
  auto Find(Values& values, int row, int column) const -> decltype(values.data()) {
    const int s = supernode_of[column];
    const int* first = ls + pi[s];
    const int* last = ls + pi[s + 1];
    const int* found = std::lower_bound(first, last, row);
    if (found == last || *found != row) return nullptr;
    const int rows = pi[s + 1] - pi[s];
    return values.data() + px[s] + static_cast<long long>(column - super[s]) * rows +
           (found - first);
  }

  int nsuper;
  const int* super;
  const int* pi;
  const int* px;
  const int* ls;
  std::vector<int> supernode_of;
};

// Takahashi recurrences by supernodes (the blocked form of TakahashiInverseSubset, which is the
// column-by-column reference). For supernode s with columns C and rows R below them,
// L = [L_CC; L_RC], Y = L_RC L_CC^-1 is the unit-lower block of the LDL' form and
//   Z_RC = -Z_RR Y,   Z_CC = (L_CC L_CC^T)^-1 - Y^T Z_RC,
// where Z_RR lies in later supernodes (the supernodal pattern, relaxed amalgamation included, is
// closed under the elimination tree). Dense blocks, so the work runs at matrix-product speed.
// Dense scratch of InvertSupernode, one per thread, reused from supernode to supernode.
struct InversionWorkspace {
  Eigen::MatrixXd y, z_rr, l_cc_inverse;
};

// Writes supernode s's block of Z (in L's value layout) from the blocks of its ancestors; returns
// false if the pattern is not closed (a broken factor).
bool InvertSupernode(const cholmod_factor& L, const SupernodalLayout& layout, int s, double* z,
                     InversionWorkspace* work) {
  using internal::BlockRef;
  using internal::ConstBlockRef;
  const double* l_values = static_cast<const double*>(L.x);
  const int k1 = layout.super[s];
  const int columns = layout.super[s + 1] - k1;
  const int rows = layout.pi[s + 1] - layout.pi[s];
  const int below = rows - columns;
  const int* below_rows = layout.ls + layout.pi[s] + columns;
  const double* l_block = l_values + layout.px[s];
  double* z_block = z + layout.px[s];
  const ConstBlockRef l_cc{l_block, columns, columns, rows};
  Eigen::MatrixXd& y = work->y;
  Eigen::MatrixXd& z_rr = work->z_rr;
  Eigen::MatrixXd& l_cc_inverse = work->l_cc_inverse;
  // The products through BLAS: Eigen's own, built for any x86-64, ran the separators' blocks at a
  // fraction of OpenBLAS's speed (the selected inverse at n = 100,000: 30 s a pass).
  l_cc_inverse.setIdentity(columns, columns);
  internal::TrsmLowerBlock(/*on_the_right=*/false, /*transpose=*/false, l_cc,
                           internal::Ref(&l_cc_inverse));
  const ConstBlockRef inverse = internal::ConstRef(l_cc_inverse);
  const BlockRef z_cc{z_block, columns, columns, rows};
  internal::GemmBlock(true, false, 1.0, inverse, inverse, 0.0, z_cc);
  if (below == 0) return true;
  y = Eigen::Map<const Eigen::MatrixXd, 0, Eigen::OuterStride<>>(l_block + columns, below, columns,
                                                                 Eigen::OuterStride<>(rows));
  internal::TrsmLowerBlock(/*on_the_right=*/true, /*transpose=*/false, l_cc, internal::Ref(&y));

  // Gather the lower triangle of Z_RR, a run of rows of R that share a supernode t at a time: their
  // columns of Z sit side by side in t's block, and R from the run on is a subset of t's rows,
  // found by one merge.
  z_rr.resize(below, below);
  for (int a = 0; a < below;) {
    const int t = layout.supernode_of[below_rows[a]];
    int run_end = a + 1;
    while (run_end < below && below_rows[run_end] < layout.super[t + 1]) ++run_end;
    const int* t_rows = layout.ls + layout.pi[t];
    const int t_count = layout.pi[t + 1] - layout.pi[t];
    const double* t_block = z + layout.px[t];
    int q = below_rows[a] - layout.super[t];  // Row a of R is column a's own diagonal row in t.
    for (int b = a; b < below; ++b) {
      while (q < t_count && t_rows[q] < below_rows[b]) ++q;
      if (q == t_count || t_rows[q] != below_rows[b]) return false;
      // Rows b of R against the columns a..run_end-1 (those with column <= row).
      const int last_column = std::min(b, run_end - 1);
      for (int c = a; c <= last_column; ++c) {
        z_rr(b, c) = t_block[static_cast<long long>(below_rows[c] - layout.super[t]) * t_count + q];
      }
    }
    a = run_end;
  }
  // Z_RC = -Z_RR Y straight into the block's lower rows, then Z_CC -= Y^T Z_RC.
  const BlockRef z_rc{z_block + columns, below, columns, rows};
  internal::SymmLowerLeft(-1.0, internal::ConstRef(z_rr), internal::ConstRef(y), 0.0, z_rc);
  internal::GemmBlock(true, false, -1.0, internal::ConstRef(y), {z_rc.data, below, columns, rows},
                      1.0, z_cc);
  return true;
}

// Supernode s needs only the blocks of its ancestors, so disjoint subtrees of the supernodal
// elimination tree can be inverted at the same time once everything above them is done. The
// schedule: split the largest subtree (its root joins the serial top part) until no subtree holds
// more than a share 1 / (2 kInversionLanes) of the work, then hand the subtrees, largest first, to
// the threads. The split does not depend on the thread count, and the top always runs with BLAS's
// threads and every subtree with one: a threaded OpenBLAS (Debian's default, openblas-pthread)
// sums a block differently with one thread and with two, so a schedule that followed the thread
// count, or a subtree that took BLAS's threads when run alone, would change the last bits of Z
// between thread counts. So Z is bit-identical for any thread count. CHOLMOD postorders the tree,
// so a subtree is a contiguous range [first, s]; if it were not, the whole inversion runs serially.
struct InversionSchedule {
  std::vector<int> top;       // Supernodes to invert first, serially, in this order.
  std::vector<int> subtrees;  // Roots of disjoint subtrees, largest first.
  std::vector<int> first;     // Lowest supernode of each subtree (postorder: the range [first, s]).
};

// Enough subtrees for this many threads (more threads share them dynamically).
constexpr int kInversionLanes = 8;

InversionSchedule ScheduleInversion(const SupernodalLayout& layout) {
  const int nsuper = layout.nsuper;
  InversionSchedule schedule;
  schedule.first.resize(nsuper);
  std::vector<int> parent(nsuper, -1), count(nsuper, 1);
  std::vector<double> work(nsuper);
  std::vector<std::vector<int>> children(nsuper);
  std::vector<int> roots;
  bool postordered = true;
  for (int s = 0; s < nsuper; ++s) {
    const int columns = layout.super[s + 1] - layout.super[s];
    const int rows = layout.pi[s + 1] - layout.pi[s];
    work[s] = static_cast<double>(columns) * rows * rows;
    schedule.first[s] = s;
    if (rows > columns) {
      const int p = layout.supernode_of[layout.ls[layout.pi[s] + columns]];
      if (p <= s) postordered = false;
      parent[s] = p;
    } else {
      roots.push_back(s);
    }
  }
  // Children before parents (p > s), so one upward sweep accumulates subtree work and extent.
  for (int s = 0; s < nsuper && postordered; ++s) {
    const int p = parent[s];
    if (p < 0) continue;
    children[p].push_back(s);
    work[p] += work[s];
    count[p] += count[s];
    schedule.first[p] = std::min(schedule.first[p], schedule.first[s]);
  }
  for (int s = 0; s < nsuper && postordered; ++s)
    if (s - schedule.first[s] + 1 != count[s]) postordered = false;
  if (!postordered) {
    for (int s = nsuper - 1; s >= 0; --s) schedule.top.push_back(s);
    return schedule;
  }
  std::vector<int> frontier = roots;
  auto by_work = [&work](int a, int b) { return work[a] < work[b]; };
  for (;;) {
    double total = 0.0;
    for (int s : frontier) total += work[s];
    auto largest = std::max_element(frontier.begin(), frontier.end(), by_work);
    if (largest == frontier.end() || children[*largest].empty() ||
        work[*largest] <= total / (2.0 * kInversionLanes) ||
        frontier.size() > static_cast<size_t>(64 * kInversionLanes))
      break;
    const int s = *largest;
    frontier.erase(largest);
    schedule.top.push_back(s);
    frontier.insert(frontier.end(), children[s].begin(), children[s].end());
  }
  // Split roots are ancestors of what remains, and a parent has a larger index than its children.
  std::sort(schedule.top.rbegin(), schedule.top.rend());
  std::sort(frontier.begin(), frontier.end(), [&work](int a, int b) { return work[a] > work[b]; });
  schedule.subtrees = frontier;
  return schedule;
}

// Z on the pattern of L, in L's value layout. Returns the number of subtrees run concurrently (0
// when it ran serially). stop_requested is polled before every supernode of the top and every
// subtree; once it says stop, *stopped is set and the rest is skipped (Z is then incomplete). The
// poll changes no arithmetic, so a run that is not stopped gives the same bits as before.
int SupernodalSelectedInverse(const cholmod_factor& L, const SupernodalLayout& layout, int threads,
                              const std::function<bool()>& stop_requested,
                              std::vector<double>* z_out, bool* stopped) {
  // Every entry of z is written below (each supernode's block, top and bottom rows), so a reused
  // buffer needs no clearing: at n = 100,000 a fresh zeroed buffer cost more in page faults than
  // the arithmetic.
  std::vector<double>& z = *z_out;
  z.resize(L.xsize);
  const InversionSchedule schedule = ScheduleInversion(layout);
  bool closed = true;
  InversionWorkspace serial;
  // The top of the tree holds the largest supernodes (the separators: thousands of columns for a
  // full-scale taper at n = 100,000), so its products use BLAS's threads; below, the subtrees run
  // side by side, or one after another with one thread, with one BLAS thread each.
  *stopped = false;
  for (int s : schedule.top) {
    if (stop_requested()) {
      *stopped = true;
      return 0;
    }
    closed = InvertSupernode(L, layout, s, z.data(), &serial) && closed;
  }
  const int count = static_cast<int>(schedule.subtrees.size());
  const bool concurrent = threads > 1 && count > 1;
  const internal::SingleThreadedBlas one_blas_thread;
  // stop_requested is the user's callback: only the calling thread asks it (ParallelStop).
  internal::ParallelStop stop(stop_requested);
#pragma omp parallel num_threads(threads) if (concurrent) reduction(&& : closed)
  {
    InversionWorkspace work;
#pragma omp for schedule(dynamic, 1)
    for (int k = 0; k < count; ++k) {
      if (stop()) continue;
      const int root = schedule.subtrees[k];
      for (int s = root; s >= schedule.first[root]; --s)
        closed = InvertSupernode(L, layout, s, z.data(), &work) && closed;
    }
  }
  *stopped = stop.stopped();
  if (*stopped) return 0;
  if (!closed)
    throw std::logic_error("supernodal pattern is not closed under the elimination tree");
  return concurrent ? count : 0;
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
  cholmod_factor* factor = nullptr;  // Symbolic after AnalysePattern, numeric after Factorize.
  // cholmod_solve2's reusable solution and workspace.
  mutable cholmod_dense* solution = nullptr;
  // Z on the pattern of L, reused between SparseInverseSubset calls.
  mutable std::vector<double> inverse_buffer;
  mutable cholmod_dense* workspace_y = nullptr;
  mutable cholmod_dense* workspace_e = nullptr;
  SparseMatrix pattern;              // The analysed lower triangle (its index arrays matter).
  bool factorized = false;           // The last Factorize succeeded.
  mutable FactorizationStats stats;  // Mutable: SparseInverseSubset records its schedule.
  mutable std::string message;       // Filled by RecordCholmodError.
};

const char* CholmodCholesky::ToString(Ordering ordering) {
  return CholmodOrderingName(CholmodOrderingCode(ordering));
}

CholmodCholesky::CholmodCholesky() : CholmodCholesky(Ordering::kMetis) {}

CholmodCholesky::CholmodCholesky(Ordering ordering) : impl_(std::make_unique<Impl>(ordering)) {}

CholmodCholesky::~CholmodCholesky() = default;

bool CholmodCholesky::AnalysePattern(const SparseMatrix& lower, std::string* error) {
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
    if (error) *error = "CholmodCholesky: Factorize called before a successful AnalysePattern";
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
      *error = "CholmodCholesky: the pattern differs from the analysed one (call AnalysePattern)";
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
  // Many right-hand sides (the full-scale model's 400 columns: a third of a fit at n = 100,000) in
  // fixed blocks of columns, solved concurrently with a CHOLMOD workspace each and one BLAS thread
  // per block; blocks of a fixed width keep every column's result independent of the thread count.
  constexpr Eigen::Index kSolveBlock = 50;
  const Eigen::Index blocks = (rhs.cols() + kSolveBlock - 1) / kSolveBlock;
  if (blocks > 1) {
    const double work = 4.0 * static_cast<double>(impl.stats.nnz_factor) * rhs.cols();
    const int threads = std::min<int>(static_cast<int>(blocks), internal::ThreadCount(0, work));
    Eigen::MatrixXd result(rhs.rows(), rhs.cols());
    int failed = 0;
    const internal::SingleThreadedBlas one_blas_thread;  // at any `threads`, for the same results
#pragma omp parallel for schedule(dynamic, 1) num_threads(threads) reduction(+ : failed) if (threads > 1)
    for (Eigen::Index block = 0; block < blocks; ++block) {
      const Eigen::Index first = block * kSolveBlock;
      const Eigen::Index count = std::min(kSolveBlock, rhs.cols() - first);
      cholmod_common local;
      cholmod_start(&local);
      local.print = 0;
      local.error_handler = nullptr;
      cholmod_dense b = DenseView(rhs);
      b.ncol = static_cast<size_t>(count);
      b.nzmax = b.nrow * b.ncol;
      b.x = const_cast<double*>(rhs.data()) + first * rhs.rows();
      cholmod_dense* x = nullptr;
      cholmod_dense* y = nullptr;
      cholmod_dense* e = nullptr;
      if (cholmod_solve2(CHOLMOD_A, impl.factor, &b, nullptr, &x, nullptr, &y, &e, &local) &&
          x != nullptr) {
        const Eigen::OuterStride<> stride(static_cast<Eigen::Index>(x->d));
        result.middleCols(first, count) =
            Eigen::Map<const Eigen::MatrixXd, 0, Eigen::OuterStride<>>(
                static_cast<const double*>(x->x), rhs.rows(), count, stride);
      } else {
        ++failed;
      }
      cholmod_free_dense(&x, &local);
      cholmod_free_dense(&y, &local);
      cholmod_free_dense(&e, &local);
      cholmod_finish(&local);
    }
    if (failed > 0) {
      return Eigen::MatrixXd::Constant(rhs.rows(), rhs.cols(),
                                       std::numeric_limits<double>::quiet_NaN());
    }
    return result;
  }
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
  std::lock_guard<std::mutex> lock(impl.mutex);
  SparseMatrix subset = impl.pattern;
  if (!impl.factorized) {
    std::fill(subset.valuePtr(), subset.valuePtr() + subset.nonZeros(),
              std::numeric_limits<double>::quiet_NaN());
    return subset;
  }
  const cholmod_factor& L = *impl.factor;
  const SupernodalLayout layout(L);
  std::vector<double>& z = impl.inverse_buffer;
  const int threads = internal::ThreadCount(0, static_cast<double>(L.xsize) * 20.0);
  bool stopped = false;
  impl.stats.inversion_subtrees = SupernodalSelectedInverse(
      L, layout, threads, [this] { return StopRequested(); }, &z, &stopped);
  if (stopped) {
    std::fill(subset.valuePtr(), subset.valuePtr() + subset.nonZeros(),
              std::numeric_limits<double>::quiet_NaN());
    return subset;
  }

  // z holds Z = (P K P^T)^-1 on the pattern of L; K^-1(r, c) = Z(pinv[r], pinv[c]). The pattern of
  // L contains the permuted pattern of K, so every lookup hits.
  const int n = static_cast<int>(L.n);
  const int* perm = static_cast<const int*>(L.Perm);
  std::vector<int> inverse_permutation(n);
  for (int k = 0; k < n; ++k) inverse_permutation[perm != nullptr ? perm[k] : k] = k;
#pragma omp parallel for schedule(static) num_threads(threads) if (threads > 1)
  for (int c = 0; c < subset.outerSize(); ++c) {
    const int b = inverse_permutation[c];
    for (SparseMatrix::InnerIterator it(subset, c); it; ++it) {
      const int a = inverse_permutation[it.row()];
      const double* entry = layout.Find(z, std::max(a, b), std::min(a, b));
      it.valueRef() = entry ? *entry : std::numeric_limits<double>::quiet_NaN();
    }
  }
  return subset;
}

const FactorizationStats& CholmodCholesky::stats() const { return impl_->stats; }

}  // namespace levgp
