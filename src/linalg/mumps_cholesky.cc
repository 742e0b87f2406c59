// MumpsCholesky: the checks and the bookkeeping of each call on rank 0, which then announces the
// step to the other ranks (linalg/mpi/protocol.h) and runs its own part of it on the MUMPS
// instance they share (linalg/mumps/mumps_instance.h).
#include "levgp/linalg/mumps_cholesky.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <functional>
#include <limits>
#include <memory>
#include <sstream>
#include <stdexcept>
#include <vector>

#include "levgp/kernels/kernel.h"
#include "levgp/kernels/sparse_matrix.h"
#include "levgp/linalg/rank_samples.h"
#include "linalg/mpi/group.h"
#include "linalg/mpi/protocol.h"
#include "linalg/mumps/mumps_instance.h"

namespace levgp {
namespace {

using internal::EnsureMpi;
using internal::FinalizeAtExit;
using internal::Group;
using internal::Infog;
using internal::kParallelCode;
using internal::MumpsError;
using internal::Rinfog;
using internal::TheGroup;
using internal::UsedOrdering;

bool Refuse(const char* what, std::string* error) {
  if (error) *error = std::string("MumpsCholesky: ") + what;
  return false;
}

int OrderingCode(MumpsCholesky::Ordering ordering) {
  switch (ordering) {
    case MumpsCholesky::Ordering::kAmd:
      return 0;
    case MumpsCholesky::Ordering::kAuto:
      return 7;
    case MumpsCholesky::Ordering::kPtScotch:
      return kParallelCode;
    default:
      return 5;
  }
}

// What k(x_i, x_j) depends on (not the noise): the ranks recompute their entries when it changes.
std::vector<double> BaseKernelDescription(const Kernel& kernel) {
  std::vector<double> description = {
      static_cast<double>(kernel.type()), static_cast<double>(kernel.smoothness()),
      kernel.signal_variance(), kernel.length_scale2(), kernel.support_radius()};
  description.insert(description.end(), kernel.input_scales().begin(), kernel.input_scales().end());
  return description;
}

// Enlarging MUMPS's workspace estimate (ICNTL(14), percent) after INFOG(1) = -8 or -9.
constexpr int kWorkspacePercent = 30;
constexpr int kWorkspaceRetries = 3;

}  // namespace

struct MumpsCholesky::Impl {
  int instance = 0;
  std::unique_ptr<internal::MumpsInstance> mumps;
  FactorizationStats stats;
  int n = 0;             // samples of the analysis
  SparseMatrix pattern;  // AnalysePattern's lower triangle (its values are not used)
  bool factorized = false;
  double log_determinant = 0.0;
  int workspace_percent = kWorkspacePercent;
  bool kernel_rows = false;  // analysed by AnalyseKernel: K is assembled on the ranks
  bool on_ranks = false;     // from the ranks' blocks (AnalyseKernelOnRanks)
  // What the ranks' rows hold (DistributedFactorization::ShareOutputs and the rest): Y since the
  // analysis, alpha and diag(K^-1) of the current factorisation.
  bool outputs_shared = false, solved_shared = false, diagonal_shared = false;
  bool rows_coloured = false;       // ColourRows since the last analysis
  std::vector<double> sent_kernel;  // what the ranks' k(x_i, x_j) were computed with

  // One numeric factorisation: step(ICNTL(14)) announces and runs it; retried with a larger
  // workspace after INFOG(1) = -8 or -9; then INFOG(12) and the determinant.
  bool FactorizeWith(const std::function<void(int percent)>& step, std::string* error);

  void Announce(int step, int argument = 0) const {
    int header[3] = {step, instance, argument};
    internal::BroadcastHeader(header);
  }
};

MumpsCholesky::MumpsCholesky() : MumpsCholesky(Ordering::kMetis) {}

MumpsCholesky::MumpsCholesky(Ordering ordering) : impl_(std::make_unique<Impl>()) {
  if (EnsureMpi(nullptr, nullptr)) std::atexit(FinalizeAtExit);
  Group& group = TheGroup();
  if (group.rank != 0) {
    throw std::logic_error(
        "MumpsCholesky is driven from rank 0; ranks > 0 run MpiSession::ServeWorkers");
  }
  impl_->instance = group.next_instance++;
  impl_->Announce(internal::kCreate, OrderingCode(ordering));
  impl_->mumps = std::make_unique<internal::MumpsInstance>(OrderingCode(ordering));
}

MumpsCholesky::~MumpsCholesky() {
  impl_->Announce(internal::kDestroy);
  impl_->mumps.reset();
}

int MumpsCholesky::ranks() const { return TheGroup().size; }

bool MumpsCholesky::AnalysePattern(const SparseMatrix& lower, std::string* error) {
  Impl& impl = *impl_;
  impl.factorized = false;
  if (lower.rows() != lower.cols() || !lower.isCompressed()) {
    if (error) *error = "MumpsCholesky: the matrix is not square and compressed";
    return false;
  }
  if (!impl.mumps->initialized()) {
    if (error) *error = MumpsError("initialisation", impl.mumps->id());
    return false;
  }
  impl.kernel_rows = false;
  impl.rows_coloured = false;
  impl.Announce(internal::kAnalyse);
  impl.mumps->Analyse(&lower);
  if (Infog(impl.mumps->id(), 1) < 0) {
    impl.pattern.resize(0, 0);
    if (error) *error = MumpsError("analysis", impl.mumps->id());
    return false;
  }
  impl.pattern = lower;
  impl.n = static_cast<int>(lower.rows());
  ++impl.stats.analyses;
  impl.stats.ordering = UsedOrdering(impl.mumps->id());
  return true;
}

bool MumpsCholesky::Factorize(const SparseMatrix& lower, std::string* error) {
  Impl& impl = *impl_;
  impl.factorized = false;
  if (impl.kernel_rows) {
    if (error) *error = "MumpsCholesky: analysed by AnalyseKernel; factorise with FactorizeKernel";
    return false;
  }
  if (impl.pattern.rows() == 0 && lower.rows() != 0) {
    if (error) *error = "MumpsCholesky: Factorize called before a successful AnalysePattern";
    return false;
  }
  const SparseMatrix& p = impl.pattern;
  if (lower.rows() != p.rows() || lower.nonZeros() != p.nonZeros() || !lower.isCompressed() ||
      !std::equal(p.outerIndexPtr(), p.outerIndexPtr() + p.cols() + 1, lower.outerIndexPtr()) ||
      !std::equal(p.innerIndexPtr(), p.innerIndexPtr() + p.nonZeros(), lower.innerIndexPtr())) {
    if (error)
      *error = "MumpsCholesky: the pattern differs from the analysed one (call AnalysePattern)";
    return false;
  }
  return impl.FactorizeWith(
      [&](int percent) {
        impl.Announce(internal::kFactorize, percent);
        impl.mumps->Factorize(&lower, percent);
      },
      error);
}

bool MumpsCholesky::Impl::FactorizeWith(const std::function<void(int percent)>& step,
                                        std::string* error) {
  factorized = false;
  const DMUMPS_STRUC_C& id = mumps->id();
  for (int attempt = 0;; ++attempt) {
    step(workspace_percent);
    const int status = Infog(id, 1);
    if ((status == -8 || status == -9) && attempt < kWorkspaceRetries) {
      workspace_percent *= 2;
      continue;
    }
    if (status < 0) {
      if (error) *error = MumpsError("numeric factorisation", id);
      return false;
    }
    break;
  }
  ++stats.factorizations;
  // SYM = 1 does not stop at a negative pivot: it counts them in INFOG(12) (outside the ScaLAPACK
  // root, where one is error -40) and goes on, so an indefinite K must be caught here. det K =
  // RINFOG(12) 2^INFOG(34).
  const double mantissa = Rinfog(id, 12);
  if (Infog(id, 12) > 0 || !(mantissa > 0.0)) {
    if (error) {
      std::ostringstream s;
      s << "kernel matrix is not positive definite (MUMPS: INFOG(12) = " << Infog(id, 12)
        << " negative pivots, determinant mantissa RINFOG(12) = " << mantissa
        << ", INFOG(1) = " << Infog(id, 1) << ", INFOG(2) = " << Infog(id, 2) << ")";
      *error = s.str();
    }
    return false;
  }
  log_determinant = std::log(mantissa) + Infog(id, 34) * std::log(2.0);
  // INFOG(29): entries of the factors over all ranks; a negative value counts millions.
  const long long entries = Infog(id, 29);
  stats.nnz_factor = entries >= 0 ? entries : -entries * 1000000LL;
  stats.flops = Rinfog(id, 3);
  stats.largest_front = Infog(id, 11);
  factorized = true;
  return true;
}

bool MumpsCholesky::AnalyseKernel(const Kernel& kernel, const Eigen::MatrixXd& points,
                                  std::string* error) {
  return AnalyseKernelFrom(kernel, static_cast<int>(points.rows()), static_cast<int>(points.cols()),
                           &points, 0, error);
}

bool MumpsCholesky::AnalyseKernelOnRanks(const Kernel& kernel, const RankSamples& samples,
                                         std::string* error) {
  if (samples.handle == 0 || samples.n > std::numeric_limits<int>::max() / 2) {
    if (error) *error = "MumpsCholesky: AnalyseKernelOnRanks needs samples read on the ranks";
    return false;
  }
  return AnalyseKernelFrom(kernel, static_cast<int>(samples.n), samples.dims, nullptr,
                           samples.handle, error);
}

bool MumpsCholesky::AnalyseKernelFrom(const Kernel& kernel, int n, int dims,
                                      const Eigen::MatrixXd* points, int samples,
                                      std::string* error) {
  Impl& impl = *impl_;
  impl.factorized = false;
  impl.kernel_rows = false;
  impl.rows_coloured = false;
  impl.outputs_shared = impl.solved_shared = impl.diagonal_shared = false;
  impl.sent_kernel.clear();
  impl.pattern.resize(0, 0);
  impl.n = 0;
  std::string invalid;
  if (n == 0 || !kernel.IsCompact() || !kernel.IsValid(dims, &invalid)) {
    if (error) {
      *error = "MumpsCholesky: AnalyseKernel needs points and a valid compact kernel" +
               (invalid.empty() ? std::string() : ": " + invalid);
    }
    return false;
  }
  if (!impl.mumps->initialized()) {
    if (error) *error = MumpsError("initialisation", impl.mumps->id());
    return false;
  }
  impl.Announce(internal::kAnalyseKernel, samples);
  impl.mumps->AnalyseKernel(&kernel, points, samples);
  impl.sent_kernel = BaseKernelDescription(kernel);
  if (Infog(impl.mumps->id(), 1) < 0) {
    if (error) *error = MumpsError("analysis", impl.mumps->id());
    return false;
  }
  impl.n = n;
  impl.on_ranks = samples != 0;
  impl.kernel_rows = true;
  ++impl.stats.analyses;
  impl.stats.ordering = UsedOrdering(impl.mumps->id());
  return true;
}

bool MumpsCholesky::FactorizeKernel(const Kernel& kernel, Modulation modulation,
                                    const Eigen::VectorXd& leverage, double added,
                                    std::string* error) {
  Impl& impl = *impl_;
  impl.factorized = false;
  impl.solved_shared = impl.diagonal_shared = false;
  if (!impl.kernel_rows) {
    if (error) *error = "MumpsCholesky: FactorizeKernel called before a successful AnalyseKernel";
    return false;
  }
  if (leverage.size() != impl.n) {
    if (error) *error = "MumpsCholesky: one leverage per sample is needed";
    return false;
  }
  // The ranks recompute k(x_i, x_j) only for a new kernel; the noise and jitter go every time.
  const std::vector<double> description = BaseKernelDescription(kernel);
  bool changed = description != impl.sent_kernel;
  const bool ok = impl.FactorizeWith(
      [&](int percent) {
        impl.Announce(internal::kFactorizeKernel, percent);
        impl.mumps->FactorizeKernel(&kernel, modulation, &leverage, added, changed, percent);
        changed = false;
      },
      error);
  impl.sent_kernel = description;
  return ok;
}

bool MumpsCholesky::ShareOutputs(const Eigen::MatrixXd& outputs, std::string* error) {
  Impl& impl = *impl_;
  if (!impl.kernel_rows) return Refuse("ShareOutputs needs a successful AnalyseKernel", error);
  if (outputs.rows() != impl.n) return Refuse("ShareOutputs needs one row per sample", error);
  impl.Announce(internal::kShareOutputs);
  impl.mumps->rank_rows().ShareOutputs(&outputs);
  impl.outputs_shared = true;
  impl.solved_shared = false;
  return true;
}

bool MumpsCholesky::ShareOutputsOnRanks(const Eigen::RowVectorXd& offset, std::string* error) {
  Impl& impl = *impl_;
  if (!impl.kernel_rows || !impl.on_ranks)
    return Refuse("ShareOutputsOnRanks needs a successful AnalyseKernelOnRanks", error);
  if (offset.size() != impl.mumps->rank_rows().block_width())
    return Refuse("ShareOutputsOnRanks needs one offset per output", error);
  impl.Announce(internal::kShareOutputs, 1);
  const Eigen::RowVectorXd shift = offset;
  impl.mumps->rank_rows().ShareBlockOutputs(&shift);
  impl.outputs_shared = true;
  impl.solved_shared = false;
  return true;
}

bool MumpsCholesky::SolveSharedOutputs(double* data_fit, std::string* error) {
  Impl& impl = *impl_;
  if (!impl.factorized || !impl.kernel_rows || !impl.outputs_shared)
    return Refuse("SolveSharedOutputs needs ShareOutputs and a successful FactorizeKernel", error);
  impl.Announce(internal::kSolveShared);
  impl.solved_shared = impl.mumps->SolveShared(data_fit);
  if (!impl.solved_shared && error) *error = MumpsError("solve", impl.mumps->id());
  return impl.solved_shared;
}

Eigen::MatrixXd MumpsCholesky::GatherSolution() const {
  const Impl& impl = *impl_;
  if (!impl.solved_shared) return Eigen::MatrixXd();
  impl.Announce(internal::kGatherSolution);
  return impl.mumps->rank_rows().GatherSolution();
}

bool MumpsCholesky::ShareInverseDiagonal(const Eigen::VectorXd& diagonal, std::string* error) {
  Impl& impl = *impl_;
  if (!impl.factorized || !impl.kernel_rows)
    return Refuse("ShareInverseDiagonal needs a successful FactorizeKernel", error);
  if (diagonal.size() != impl.n)
    return Refuse("ShareInverseDiagonal needs one value per sample", error);
  impl.Announce(internal::kShareDiagonal);
  impl.mumps->rank_rows().ShareInverseDiagonal(&diagonal);
  impl.diagonal_shared = true;
  return true;
}

bool MumpsCholesky::ProbeDiagonalOnRows(const std::vector<int>& colour, int colours,
                                        const Eigen::VectorXd& sign, int block,
                                        const std::function<bool()>& should_stop,
                                        std::string* error) {
  Impl& impl = *impl_;
  impl.diagonal_shared = false;
  if (!impl.factorized || !impl.kernel_rows)
    return Refuse("ProbeDiagonalOnRows needs a successful FactorizeKernel", error);
  const bool from_ranks = colour.empty() && sign.size() == 0;
  if (from_ranks && !impl.rows_coloured)
    return Refuse("ProbeDiagonalOnRows: no colours given and none from ColourRows", error);
  if (from_ranks) colours = impl.mumps->rank_colours();
  if ((!from_ranks && (static_cast<int>(colour.size()) != impl.n || sign.size() != impl.n)) ||
      block < 1 || colours < 1)
    return Refuse("ProbeDiagonalOnRows: colours or signs of the wrong size", error);
  impl.Announce(internal::kProbeSetup);
  impl.mumps->ProbeSetup(&colour, &sign, colours, block, true, from_ranks);
  for (int first = 0; first < colours; first += block) {
    if (should_stop && should_stop()) return Refuse("cancelled between probe blocks", error);
    impl.Announce(internal::kProbeBlock, first);
    if (!impl.mumps->ProbeBlock(first, nullptr)) {
      if (Infog(impl.mumps->id(), 1) < 0) {
        if (error) *error = MumpsError("probe solve", impl.mumps->id());
        return false;
      }
      return Refuse("ProbeDiagonalOnRows: a row outside every colour", error);
    }
  }
  impl.diagonal_shared = true;
  return true;
}

int MumpsCholesky::num_rows() const { return impl_->kernel_rows ? impl_->n : 0; }

bool MumpsCholesky::RunRowPass(
    int code, const char* pass, unsigned needs, const Kernel* kernel,
    const std::function<bool(internal::RankRows& rows, bool kernel_changed)>& on_root,
    std::string* error) const {
  Impl& impl = *impl_;
  auto refuse = [&](const char* what) {
    if (error) *error = std::string("MumpsCholesky: ") + pass + " needs " + what;
    return false;
  };
  if (!impl.kernel_rows) return refuse("a successful AnalyseKernel");
  if ((needs & kRowOutputs) && !impl.outputs_shared) return refuse("ShareOutputs first");
  if ((needs & kRowSolution) && !impl.solved_shared)
    return refuse("SolveSharedOutputs on the ranks");
  if ((needs & kRowInverseDiagonal) && !impl.diagonal_shared)
    return refuse("the inverse diagonal on the ranks");
  // The ranks recompute k(x_i, x_j) only for a new kernel (RankRows::ShareKernel).
  const std::vector<double> description =
      kernel ? BaseKernelDescription(*kernel) : std::vector<double>();
  const bool changed = kernel && description != impl.sent_kernel;
  impl.Announce(internal::kRowPass, code);
  const bool ok = on_root(impl.mumps->rank_rows(), changed);
  if (kernel) impl.sent_kernel = description;
  if (!ok && error) *error = internal::MumpsError("solve on the rows", impl.mumps->id());
  return ok;
}

bool MumpsCholesky::ColourRows(double distance, std::uint64_t seed, int* colours,
                               std::string* error) {
  Impl& impl = *impl_;
  if (!impl.factorized || !impl.kernel_rows)
    return Refuse("ColourRows needs a successful FactorizeKernel", error);
  if (!(distance > 0.0) || !std::isfinite(distance))
    return Refuse("ColourRows: the distance must be positive and finite", error);
  impl.Announce(internal::kColourRows);
  const int made = impl.mumps->ColourRows(distance, seed);
  impl.rows_coloured = true;
  if (colours) *colours = made;
  return true;
}

std::vector<int> MumpsCholesky::row_colours() const {
  const Impl& impl = *impl_;
  if (!impl.rows_coloured) return {};
  impl.Announce(internal::kGatherColours);
  return impl.mumps->GatherRowColours();
}

long long MumpsCholesky::halo_points() const { return impl_->mumps->rank_rows().halo_points(); }

std::vector<int> MumpsCholesky::row_ranks() const {
  return impl_->kernel_rows ? impl_->mumps->rank_rows().row_ranks() : std::vector<int>();
}

Eigen::MatrixXd MumpsCholesky::Solve(const Eigen::MatrixXd& rhs) const {
  const Impl& impl = *impl_;
  if (!impl.factorized)
    throw std::logic_error("MumpsCholesky::Solve before a successful Factorize");
  if (rhs.rows() != impl.n)
    throw std::invalid_argument("MumpsCholesky::Solve: right-hand side has the wrong size");
  Eigen::MatrixXd solution = rhs;
  if (rhs.cols() == 0 || rhs.rows() == 0) return solution;
  impl.Announce(internal::kSolve);
  impl.mumps->Solve(&solution);
  if (Infog(impl.mumps->id(), 1) < 0)
    throw std::runtime_error(MumpsError("solve", impl.mumps->id()));
  return solution;
}

double MumpsCholesky::LogDeterminant() const { return impl_->log_determinant; }

// The cost of ICNTL(30) grows with the entries asked for: the diagonal alone is far cheaper than
// the whole pattern, yet several times CHOLMOD's (docs/scale_out.md).
SparseMatrix MumpsCholesky::InverseEntries(const SparseMatrix& wanted) const {
  const Impl& impl = *impl_;
  const int n = static_cast<int>(wanted.rows());
  SparseMatrix inverse = wanted;
  if (n == 0) return inverse;
  std::vector<MUMPS_INT> pointers(n + 1), rows(wanted.nonZeros());
  for (int j = 0; j <= n; ++j) pointers[j] = wanted.outerIndexPtr()[j] + 1;
  for (Eigen::Index k = 0; k < wanted.nonZeros(); ++k) rows[k] = wanted.innerIndexPtr()[k] + 1;
  std::vector<double> values(wanted.nonZeros(), 0.0);
  impl.Announce(internal::kInverse);
  impl.mumps->Inverse(&pointers, &rows, &values);
  if (Infog(impl.mumps->id(), 1) < 0)
    throw std::runtime_error(MumpsError("entries of the inverse", impl.mumps->id()));
  // Read back through the (possibly reordered) arrays: column j's entries, located by row.
  double* out = inverse.valuePtr();
  for (int j = 0; j < n; ++j) {
    const int* begin = wanted.innerIndexPtr() + wanted.outerIndexPtr()[j];
    const int* end = wanted.innerIndexPtr() + wanted.outerIndexPtr()[j + 1];
    for (MUMPS_INT k = pointers[j] - 1; k < pointers[j + 1] - 1; ++k) {
      const int row = static_cast<int>(rows[k]) - 1;
      const int* at = std::lower_bound(begin, end, row);
      if (at == end || *at != row)
        throw std::runtime_error("MUMPS returned an inverse entry outside the requested pattern");
      out[at - wanted.innerIndexPtr()] = values[k];
    }
  }
  return inverse;
}

SparseMatrix MumpsCholesky::SparseInverseSubset() const {
  if (!impl_->factorized)
    throw std::logic_error("MumpsCholesky::SparseInverseSubset before a successful Factorize");
  if (!impl_->kernel_rows) return InverseEntries(impl_->pattern);
  // The pattern lives on the ranks: gathered here for this call only.
  impl_->Announce(internal::kGatherPattern);
  return InverseEntries(impl_->mumps->GatherLowerPattern());
}

Eigen::VectorXd MumpsCholesky::InverseDiagonal() const {
  if (!impl_->factorized)
    throw std::logic_error("MumpsCholesky::InverseDiagonal before a successful Factorize");
  const int n = impl_->n;
  SparseMatrix diagonal(n, n);
  diagonal.setIdentity();
  return InverseEntries(diagonal).diagonal();
}

Eigen::VectorXd MumpsCholesky::ProbeDiagonal(const std::vector<int>& colour, int colours,
                                             const Eigen::VectorXd& sign, int block,
                                             const std::function<bool()>& should_stop) const {
  const Impl& impl = *impl_;
  if (!impl.factorized)
    throw std::logic_error("MumpsCholesky::ProbeDiagonal before a successful Factorize");
  const int n = impl.n;
  const bool from_ranks = colour.empty() && sign.size() == 0 && impl.rows_coloured;
  if (from_ranks) colours = impl.mumps->rank_colours();
  if ((!from_ranks && (static_cast<int>(colour.size()) != n || sign.size() != n)) || block < 1)
    throw std::invalid_argument("MumpsCholesky::ProbeDiagonal: colours or signs of the wrong size");
  Eigen::VectorXd diagonal = Eigen::VectorXd::Constant(n, std::nan(""));
  if (n == 0) return diagonal;
  impl.Announce(internal::kProbeSetup);
  impl.mumps->ProbeSetup(&colour, &sign, colours, block, false, from_ranks);
  for (int first = 0; first < colours; first += block) {
    if (should_stop && should_stop()) return Eigen::VectorXd();
    impl.Announce(internal::kProbeBlock, first);
    if (!impl.mumps->ProbeBlock(first, &diagonal))
      throw std::runtime_error(MumpsError("probe solve", impl.mumps->id()));
  }
  for (int i = 0; i < n; ++i) {
    if (std::isnan(diagonal[i]))
      throw std::runtime_error("MumpsCholesky::ProbeDiagonal: a row outside every colour");
  }
  return diagonal;
}

const FactorizationStats& MumpsCholesky::stats() const { return impl_->stats; }

}  // namespace levgp
