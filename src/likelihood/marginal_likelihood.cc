#include "levgp/likelihood/marginal_likelihood.h"

#include <unistd.h>

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <exception>
#include <iomanip>
#include <limits>
#include <new>
#include <random>
#include <sstream>
#include <stdexcept>

#include "kernels/blas.h"
#include "kernels/neighbour_conditional.h"
#include "kernels/parallel.h"
#include "kernels/sampled_pairs.h"
#include "levgp/kernels/neighbour_search.h"
#include "levgp/linalg/dense_cholesky.h"
#include "levgp/linalg/distributed_factorization.h"
#include "levgp/linalg/low_rank_update.h"
#include "levgp/linalg/mpi_session.h"
#include "levgp/linalg/mumps_cholesky.h"
#include "levgp/linalg/rank_tasks.h"
#include "likelihood/modulation_halves.h"
#include "likelihood/probe_colourings.h"
#include "likelihood/rank_passes/rank_passes.h"
#include "linalg/probe_signs.h"

namespace levgp {
namespace internal {

// q = cos(pi/2 g) and p = sin(pi/2 g) of the smooth modulation, exactly 0 and 1 at binary g.
void ModulationHalves(const Eigen::VectorXd& leverage, Eigen::VectorXd* q, Eigen::VectorXd* p,
                      bool* binary) {
  const Eigen::Index n = leverage.size();
  q->resize(n);
  p->resize(n);
  *binary = true;
  for (Eigen::Index i = 0; i < n; ++i) {
    const double g = leverage[i];
    if (g == 1.0) {
      (*q)[i] = 0.0;
      (*p)[i] = 1.0;
    } else if (g == 0.0) {
      (*q)[i] = 1.0;
      (*p)[i] = 0.0;
    } else {
      (*q)[i] = std::cos(0.5 * M_PI * g);
      (*p)[i] = std::sin(0.5 * M_PI * g);
      *binary = false;
    }
  }
}

}  // namespace internal

namespace {

using internal::ModulationHalves;

constexpr double kLog2Pi = 1.8378770664093454836;
// Samples on the ranks, at most: sample ids are ints on the ranks, with room for halos.
constexpr long long kMaxSamplesOnRanks = std::numeric_limits<int>::max() / 2;

// The jitter policy of FactorizeWithJitter, on the dense matrix (shifted in place).
bool FactorizeDenseWithJitter(DenseCholesky* cholesky, Eigen::MatrixXd* K, double* jitter,
                              std::string* error) {
  double applied = 0.0;
  return RetryWithJitter(
      std::abs(K->diagonal().mean()),
      [&](double added, std::string* attempt_error) {
        K->diagonal().array() += added - applied;
        applied = added;
        return cholesky->FactorizeDense(*K, attempt_error);
      },
      jitter, error);
}

}  // namespace

MarginalLikelihood::MarginalLikelihood(const Eigen::MatrixXd& inputs,
                                       const Eigen::MatrixXd& outputs, const Kernel& kernel,
                                       Modulation modulation, const LikelihoodOptions& options)
    : outputs_(outputs),
      num_samples_(static_cast<int>(outputs.rows())),
      num_outputs_(static_cast<int>(outputs.cols())),
      modulation_(modulation),
      options_(options),
      matrix_(inputs, ChooseStorage(inputs, kernel, options), options.threads, options.full_scale),
      colourings_(std::make_unique<internal::ProbeColourings>()) {
  // MUMPS only when asked for by name (kAuto never picks it), on the sparse path or as the sparse
  // part of the full-scale model.
  const bool mumps = options.solver == SolverType::kMumps && (is_sparse() || is_full_scale());
  const bool small = inputs.rows() < options.mumps_min_samples;
  if (mumps && !small) {
    std::unique_ptr<Factorization> sparse;
#ifdef LEVGP_HAVE_MUMPS
    sparse = std::make_unique<MumpsCholesky>(options.parallel_analysis
                                                 ? MumpsCholesky::Ordering::kPtScotch
                                                 : MumpsCholesky::Ordering::kMetis);
#endif
    if (sparse && is_full_scale())
      factorization_ = std::make_unique<LowRankUpdatedCholesky>(std::move(sparse));
    else
      factorization_ = std::move(sparse);
  }
  uses_mumps_ = factorization_ != nullptr;
  if (!factorization_) {
    factorization_ = Factorization::Create(is_full_scale() ? SolverType::kFullScale
                                           : is_sparse()   ? SolverType::kCholmod
                                                           : SolverType::kDense);
  }
  factorization_->set_should_stop(options_.should_stop);
  // MUMPS's ranks find K's pattern and compute B for their own rows: B is built here only if a
  // pass that still runs in this process asks for it (the gradients, the set flip gains).
  if (uses_mumps_ && is_sparse()) matrix_.DeferSparseBase();
  SetKernel(kernel, &setup_error_);
  if (setup_error_.empty() && options.solver == SolverType::kMumps &&
      (!HasMumps() || (!uses_mumps_ && !small))) {
    std::string invalid;
    options.IsValid(&invalid);
    setup_error_ = invalid;
  }
  if (is_full_scale() && modulation != Modulation::kSmooth && setup_error_.empty()) {
    // The linear modulation 1 - |g_i - g_j| does not factor into per-sample terms, so M o Q
    // would not stay low rank.
    setup_error_ = "the full-scale approximation needs the smooth modulation";
  }
}

MarginalLikelihood::MarginalLikelihood(const RankSamples& samples, const Kernel& kernel,
                                       Modulation modulation, const LikelihoodOptions& options,
                                       const Eigen::RowVectorXd& output_offset)
    : outputs_(0, std::max(samples.outputs, 0)),
      num_samples_(static_cast<int>(std::min<long long>(samples.n, kMaxSamplesOnRanks))),
      num_outputs_(samples.outputs),
      modulation_(modulation),
      options_(options),
      matrix_(Eigen::MatrixXd(0, std::max(samples.dims, 0)), KernelMatrix::Storage::kSparse,
              options.threads, options.full_scale),
      colourings_(std::make_unique<internal::ProbeColourings>()),
      rank_samples_(samples),
      output_offset_(output_offset.size() == 0 ? Eigen::RowVectorXd::Zero(num_outputs_)
                                               : output_offset) {
#ifdef LEVGP_HAVE_MUMPS
  if (options.solver == SolverType::kMumps) {
    factorization_ = std::make_unique<MumpsCholesky>(options.parallel_analysis
                                                         ? MumpsCholesky::Ordering::kPtScotch
                                                         : MumpsCholesky::Ordering::kMetis);
  }
#endif
  uses_mumps_ = factorization_ != nullptr;
  if (!factorization_) factorization_ = Factorization::Create(SolverType::kCholmod);
  factorization_->set_should_stop(options_.should_stop);
  matrix_.DeferSparseBase();
  std::string invalid;
  if (samples.handle == 0 || samples.n < 1 || samples.dims < 1 || samples.outputs < 1) {
    setup_error_ = "no samples on the ranks (read them with ReadCsvOnRanks)";
  } else if (samples.n > kMaxSamplesOnRanks) {
    setup_error_ = "too many samples (" + std::to_string(samples.n) + ")";
  } else if (!options.IsValid(&invalid)) {
    setup_error_ = invalid;
  } else if (!uses_mumps_) {
    setup_error_ = "samples on the ranks need the mumps solver (LikelihoodOptions::solver)";
  } else if (!kernel.IsCompact()) {
    setup_error_ = "samples on the ranks need a compact (Wendland) kernel";
  } else if (output_offset_.size() != num_outputs_) {
    setup_error_ = "output_offset needs one value per output";
  } else {
    SetKernel(kernel, &setup_error_);
  }
}

const char* MarginalLikelihood::solver_name() const {
  if (uses_mumps_) return is_full_scale() ? "full-scale-mumps" : "mumps";
  return is_full_scale() ? "full-scale" : (is_sparse() ? "cholmod" : "dense");
}

MarginalLikelihood::~MarginalLikelihood() = default;

bool MarginalLikelihood::ProbesInverseDiagonal() const {
  return uses_mumps_ && num_samples() > options_.probed_diagonal_above;
}

double MarginalLikelihood::OutputVariance() const {
  if (samples_on_ranks()) return levgp::OutputVariance(rank_samples_, output_offset_);
  return levgp::OutputVariance(outputs_);
}

Eigen::VectorXd MarginalLikelihood::SparseDiagonal(const Eigen::VectorXd& leverage) const {
  if (!samples_on_ranks()) return matrix_.SparseDiagonal(modulation_, leverage);
  // B_ii = k(x, x) is the same for every x (a stationary kernel at distance 0), computed as
  // KernelMatrix computes it, so that both paths see the same numbers.
  const int d = rank_samples_.dims;
  const std::vector<double> origin(static_cast<size_t>(d), 0.0);
  const double base = kernel().Evaluate(origin.data(), origin.data(), d);
  const ModulationTable table(modulation_, leverage);
  Eigen::VectorXd diagonal(num_samples());
  for (int i = 0; i < num_samples(); ++i)
    diagonal[i] = table.Value(i, i) * base + kernel().noise_variance();
  return diagonal;
}

bool MarginalLikelihood::ProbesOnRanks() const { return uses_mumps_ && is_sparse() && analysed_; }

DistributedFactorization& MarginalLikelihood::Ranks() const {
  DistributedFactorization* ranks = factorization_->distributed();
  if (ranks == nullptr) throw std::logic_error("MarginalLikelihood: K's rows do not live on ranks");
  return *ranks;
}

bool MarginalLikelihood::ColourRowsOnRanks(std::string* error) const {
  return colourings_->OnRanks(&Ranks(), kernel(),
                              options_.probe_distance * kernel().support_radius(), options_.seed,
                              error);
}

Eigen::VectorXd MarginalLikelihood::InverseDiagonal() const {
  const int n = num_samples();
  if (!ProbesInverseDiagonal()) return factorization_->InverseDiagonal();
  ProbingOptions probing;
  probing.seed = options_.seed;
  Eigen::VectorXd diagonal;
  if (ProbesOnRanks()) {
    // The colouring and the signs are made on the ranks: no process colours all the points.
    std::string error;
    if (!ColourRowsOnRanks(&error)) throw std::runtime_error(error);
    diagonal = factorization_->ProbeDiagonal({}, 0, Eigen::VectorXd(), probing.block,
                                             [this] { return StopRequested(); });
  } else {
    // The full-scale model probes its sparse part, whose support is the taper's.
    const double support =
        is_full_scale() ? matrix_.taper().support_radius() : kernel().support_radius();
    const DistanceColouring& colouring = colourings_->Here(
        matrix_.inputs(), kernel(), options_.probe_distance * support, options_.threads);
    diagonal = ProbedInverseDiagonal(*factorization_, colouring, probing,
                                     [this] { return StopRequested(); });
  }
  if (diagonal.size() != n)  // stopped between probe blocks
    return Eigen::VectorXd::Constant(n, std::numeric_limits<double>::quiet_NaN());
  // (K^-1)_ii >= 1 / K_ii (the Schur complement of K_ii is at most K_ii): a floor for the estimate.
  // K_ii = M_ii B_ii + w2 (on MUMPS K was assembled on the ranks, not here); the full-scale K_ii
  // adds the low rank's (M o Q)_ii = |U_i|^2 (M_ii = 1) to the sparse part's.
  if (factorized_leverage_.size() != n) return diagonal;
  const bool low_rank = is_full_scale() && matrix_.low_rank().rows() == n;
  const Eigen::VectorXd sparse_diagonal = SparseDiagonal(factorized_leverage_);
  for (int i = 0; i < n; ++i) {
    const double k_ii =
        sparse_diagonal[i] + (low_rank ? matrix_.low_rank().row(i).squaredNorm() : 0.0);
    diagonal[i] = std::max(diagonal[i], 1.0 / k_ii);
  }
  return diagonal;
}

bool MarginalLikelihood::ConditionOnNeighbours(const NeighbourQuery& query,
                                               NeighbourConditionals* result) const {
  const int n = num_samples();
  const Eigen::MatrixXd& weights = query.weights_are_outputs ? outputs_ : query.weights;
  if (!is_sparse() || static_cast<int>(query.block.size()) != n ||
      static_cast<int>(query.target.size()) != n ||
      (!query.weights_are_outputs && weights.rows() != n))
    return false;
  // The ranks' rows are those of the last analysis; a new pattern is analysed at the next Evaluate.
  if (uses_mumps_ && analysed_ && factorization_->distributed() != nullptr &&
      internal::ConditionOnRanks(*factorization_->distributed(), kernel(), query, result, nullptr))
    return true;
  if (samples_on_ranks()) return false;  // the samples are not here
  const int m = static_cast<int>(weights.cols());
  const bool want_explained = query.want_explained || query.leave_out > 0;
  result->mean = Eigen::MatrixXd::Zero(n, m);
  result->prior = Eigen::VectorXd::Zero(n);
  result->explained = Eigen::VectorXd::Zero(want_explained ? n : 0);
  const SparseMatrix full = matrix_.sparse_base().selfadjointView<Eigen::Lower>();
  const RowMajorMatrix& points = matrix_.points();
  const int d = static_cast<int>(points.cols());
  const double noise = kernel().noise_variance();
  int asked = 0;
  for (int k = 0; k < n; ++k) asked += query.target[k] >= 0 ? 1 : 0;
  const int threads = internal::ThreadCount(options_.threads, 2e4 * asked);
  internal::ParallelStop stop([this] { return StopRequested(); });
#pragma omp parallel num_threads(threads) if (threads > 1)
  {
    internal::NeighbourScratch scratch;
    std::vector<double> mean(m);
#pragma omp for schedule(dynamic, 16)
    for (int k = 0; k < n; ++k) {
      if (query.target[k] < 0 || stop()) continue;
      const int begin = full.outerIndexPtr()[k], count = full.outerIndexPtr()[k + 1] - begin;
      double prior = 0.0, explained = 0.0;
      internal::ConditionRow(
          kernel(), d, noise, query.leave_out, query.max_given, k, full.innerIndexPtr() + begin,
          full.valuePtr() + begin, count, [&](int j) { return query.block[j] == query.target[k]; },
          [](int j) { return j; }, [&](int j, int o) { return weights(j, o); }, m,
          [&points](int j) { return points.row(j).data(); }, mean.data(), &prior,
          want_explained ? &explained : nullptr, &scratch);
      for (int o = 0; o < m; ++o)
        result->mean(k, o) = query.residual ? outputs_(k, o) - mean[o] : mean[o];
      result->prior[k] = prior;
      if (want_explained) result->explained[k] = explained;
    }
  }
  if (stop.stopped()) {
    const double nan = std::numeric_limits<double>::quiet_NaN();
    result->mean.setConstant(nan);
    result->prior.setConstant(nan);
    result->explained.setConstant(nan);
  }
  return true;
}

bool MarginalLikelihood::NeighbourMedians(const NeighbourMedianQuery& query,
                                          Eigen::VectorXd* medians, std::string* error) const {
  if (!uses_mumps_ || !analysed_) {
    if (error) *error = "NeighbourMedians needs the sparse path on MUMPS after an Evaluate";
    return false;
  }
  if (factorization_->distributed() == nullptr) {
    if (error) *error = "this factorisation is given K: it does not assemble it from points";
    return false;
  }
  return internal::NeighbourMediansOnRanks(*factorization_->distributed(), query, medians, error);
}

const Eigen::MatrixXd& MarginalLikelihood::alpha() const {
  if (!alpha_here_ && alpha_on_ranks_) {
    alpha_ = Ranks().GatherSolution();
    alpha_here_ = true;
  }
  return alpha_;
}

bool MarginalLikelihood::ScoreBlockMoves(const BlockMoveQuery& query, BlockMoves* result,
                                         std::string* error) const {
  auto fail = [error](const std::string& what) {
    if (error) *error = what;
    return false;
  };
  *result = BlockMoves();
  const int n = num_samples();
  if (!is_sparse()) return fail("ScoreBlockMoves needs the sparse path");
  if (factorized_leverage_.size() != n) return fail("ScoreBlockMoves needs a successful Evaluate");
  if (alpha_on_ranks_) {
    // diag(K^-1) goes where alpha is: probed there, or (few samples) exact here and sent.
    if (ProbesInverseDiagonal()) {
      // The colouring and the signs are made on the ranks too (alpha_on_ranks_ implies them).
      if (!ColourRowsOnRanks(error)) return false;
      if (!Ranks().ProbeDiagonalOnRows(
              {}, 0, Eigen::VectorXd(), ProbingOptions().block, [this] { return StopRequested(); },
              error))
        return false;
    } else if (!Ranks().ShareInverseDiagonal(factorization_->InverseDiagonal(), error)) {
      return false;
    }
    return internal::ScoreBlockMovesOnRanks(Ranks(), query, result, error);
  }
  const Eigen::VectorXd inverse_diagonal = InverseDiagonal();
  const SparseMatrix full = matrix_.sparse_base().selfadjointView<Eigen::Lower>();
  const RowMajorMatrix& points = matrix_.points();
  const int d = static_cast<int>(points.cols());
  const int m = num_outputs();
  const Eigen::MatrixXd& a = alpha();
  const Eigen::VectorXd& g = factorized_leverage_;
  // Row-major copies: ScoreMoveRow reads a row's outputs and alpha as contiguous arrays.
  const RowMajorMatrix y = outputs_;
  const RowMajorMatrix alpha_rows = a;
  auto in_s = [&g](int j) { return g[j] > 0.5; };
  Eigen::VectorXd gain = Eigen::VectorXd::Constant(n, std::numeric_limits<double>::quiet_NaN());
  std::vector<char> passed(n, 0);
  const int threads = internal::ThreadCount(options_.threads, 2e4 * n);
  internal::ParallelStop stop([this] { return StopRequested(); });
#pragma omp parallel num_threads(threads) if (threads > 1)
  {
    internal::NeighbourScratch scratch;
    std::vector<double> mean(std::max(m, 1));
#pragma omp for schedule(dynamic, 16)
    for (int k = 0; k < n; ++k) {
      if (stop()) continue;
      const int begin = full.outerIndexPtr()[k], count = full.outerIndexPtr()[k + 1] - begin;
      const bool s = in_s(k);
      passed[k] = internal::ScoreMoveRow(
          kernel(), d, k, full.innerIndexPtr() + begin, full.valuePtr() + begin, count,
          [&](int j) { return in_s(j) != s; }, [](int j) { return j; },
          [&](int j, int o) { return a(j, o); }, m,
          [&points](int j) { return points.row(j).data(); }, y.row(k).data(),
          alpha_rows.row(k).data(), inverse_diagonal[k], s ? query.lambda : -query.lambda,
          mean.data(), &scratch, &gain[k]);
    }
  }
  if (stop.stopped()) return fail(kCancelledMessage);
  for (int k = 0; k < n; ++k) {
    result->screened += passed[k];
    if (passed[k] && gain[k] < query.below) result->samples.push_back(k);
  }
  result->gains.resize(static_cast<Eigen::Index>(result->samples.size()));
  for (size_t t = 0; t < result->samples.size(); ++t)
    result->gains[static_cast<Eigen::Index>(t)] = gain[result->samples[t]];
  return true;
}

bool MarginalLikelihood::SetKernel(const Kernel& kernel, std::string* error) {
  auto fail = [error](const std::string& what) {
    if (error) *error = what;
    return false;
  };
  std::string invalid;
  if (!kernel.IsValid(static_cast<int>(matrix_.inputs().cols()), &invalid))
    return fail("invalid kernel: " + invalid);
  if (is_sparse() && !kernel.IsCompact())
    return fail("the sparse path needs a compact (Wendland) kernel");
  if (is_full_scale() && kernel.IsCompact())
    return fail(
        "the full-scale approximation needs a non-compact kernel (se); a Wendland kernel "
        "is sparse already (solver cholmod)");
  factorized_leverage_.resize(0);
  try {
    bool pattern_changed = false;
    matrix_.SetKernel(kernel, &pattern_changed);
    if (pattern_changed) analysed_ = false;
    setup_error_.clear();
  } catch (const std::bad_alloc&) {
    return fail("out of memory while building the kernel matrix");
  } catch (const std::exception& e) {
    return fail(std::string("cannot build the kernel matrix: ") + e.what());
  }
  return true;
}

bool MarginalLikelihood::FactorizeAt(const Eigen::VectorXd& leverage, double* jitter,
                                     std::string* error) {
  if (is_dense()) {
    Eigen::MatrixXd K;
    matrix_.AssembleDense(modulation_, leverage, &K);
    return FactorizeDenseWithJitter(static_cast<DenseCholesky*>(factorization_.get()), &K, jitter,
                                    error);
  }
  if (uses_mumps_ && is_sparse()) {
    // K is assembled on the MPI ranks from the points: this process sends leverages, not K.
    if (!analysed_) {
      outputs_on_ranks_ = false;
      const bool analysed = samples_on_ranks()
                                ? Ranks().AnalyseKernelOnRanks(kernel(), rank_samples_, error)
                                : Ranks().AnalyseKernel(kernel(), matrix_.inputs(), error);
      if (!analysed) return false;
      analysed_ = true;
    }
    // FactorizeWithJitter's scale: the mean of K's diagonal, summed in its order.
    const Eigen::VectorXd diagonal = SparseDiagonal(leverage);
    const int n = num_samples();
    double mean_diagonal = 0.0;
    for (int j = 0; j < n; ++j) mean_diagonal += diagonal[j];
    mean_diagonal = n > 0 ? std::abs(mean_diagonal) / n : 1.0;
    return RetryWithJitter(
        mean_diagonal,
        [&](double added, std::string* attempt_error) {
          return Ranks().FactorizeKernel(kernel(), modulation_, leverage, added, attempt_error);
        },
        jitter, error);
  }
  matrix_.AssembleSparse(modulation_, leverage, &sparse_K_);
  if (!analysed_) {
    if (!factorization_->AnalysePattern(sparse_K_, error)) return false;
    analysed_ = true;
  }
  if (!FactorizeWithJitter(factorization_.get(), sparse_K_, jitter, error)) return false;
  if (!is_full_scale()) return true;
  // M o Q = [qU, pU][qU, pU]^T. At binary leverages every sample is in one half only, and the
  // sparse part couples no two samples of different halves (M = 0 there).
  std::vector<Eigen::VectorXd> weights(2);
  bool binary = true;
  ModulationHalves(leverage, &weights[0], &weights[1], &binary);
  return static_cast<LowRankUpdatedCholesky*>(factorization_.get())
      ->SetLowRank(matrix_.low_rank(), weights, binary, error);
}

bool MarginalLikelihood::Evaluate(const Eigen::VectorXd& leverage, bool want_leverage_gradient,
                                  bool want_hyper_gradient, LikelihoodEvaluation* result,
                                  std::string* error) {
  const int n = num_samples();
  if (leverage.size() != n) {
    if (error) {
      *error = "leverage has " + std::to_string(leverage.size()) + " entries for " +
               std::to_string(n) + " samples";
    }
    return false;
  }
  if (!leverage.allFinite()) {
    if (error) *error = "leverage contains a non-finite value";
    return false;
  }
  if (!setup_error_.empty()) {
    if (error) *error = setup_error_;
    return false;
  }
  ++evaluations_;
  *result = LikelihoodEvaluation();
  // Exception firewall: bad_alloc (or anything a factorisation throws) becomes a failed evaluation.
  try {
    return EvaluateUnguarded(leverage, want_leverage_gradient, want_hyper_gradient, result, error);
  } catch (const std::bad_alloc&) {
    factorized_leverage_.resize(0);
    if (error) *error = "out of memory while evaluating the likelihood";
  } catch (const std::exception& e) {
    factorized_leverage_.resize(0);
    if (error) *error = std::string("likelihood evaluation failed: ") + e.what();
  }
  return false;
}

bool MarginalLikelihood::StopRequested() const {
  return internal::AsksToStop(options_.should_stop);
}

void MarginalLikelihood::set_should_stop(std::function<bool()> should_stop) {
  options_.should_stop = should_stop;
  factorization_->set_should_stop(std::move(should_stop));
}

bool MarginalLikelihood::EvaluateUnguarded(const Eigen::VectorXd& leverage,
                                           bool want_leverage_gradient, bool want_hyper_gradient,
                                           LikelihoodEvaluation* result, std::string* error) {
  const int n = num_samples();
  // A factorisation is the unit of work nobody can interrupt (LAPACK and CHOLMOD have no hook),
  // so a stop request is honoured before one starts and before the gradients, which cost as much
  // again (K^-1 or the selected inversion).
  auto cancelled = [&] {
    if (!StopRequested()) return false;
    if (error) *error = kCancelledMessage;
    return true;
  };
  if (cancelled()) return false;
  // A value-only evaluation followed by a gradient at the same point (as PLM's line search does)
  // reuses the factorisation.
  const bool cached = factorized_leverage_.size() == n && factorized_leverage_ == leverage;
  if (cached) {
    result->jitter = factorized_jitter_;
  } else {
    factorized_leverage_.resize(0);
    alpha_here_ = alpha_on_ranks_ = false;
    if (!FactorizeAt(leverage, &result->jitter, error)) return false;
    if (uses_mumps_ && is_sparse()) {
      // K was assembled on the ranks: Y and alpha stay there too (alpha() gathers on demand).
      if (!outputs_on_ranks_ &&
          !(samples_on_ranks() ? Ranks().ShareOutputsOnRanks(output_offset_, error)
                               : Ranks().ShareOutputs(outputs_, error)))
        return false;
      outputs_on_ranks_ = true;
      if (!Ranks().SolveSharedOutputs(&data_fit_, error)) return false;
      alpha_on_ranks_ = true;
    } else {
      alpha_ = factorization_->Solve(outputs_);
      alpha_here_ = true;
    }
    factorized_leverage_ = leverage;
    factorized_jitter_ = result->jitter;
  }
  const double m = num_outputs();
  const double data_fit = alpha_on_ranks_ ? data_fit_ : (outputs_.array() * alpha_.array()).sum();
  result->log_marginal_likelihood =
      -0.5 * data_fit - 0.5 * m * factorization_->LogDeterminant() - 0.5 * n * m * kLog2Pi;
  if (!std::isfinite(result->log_marginal_likelihood)) {
    if (error) *error = "log marginal likelihood is not finite";
    return false;
  }
  if (!want_leverage_gradient && !want_hyper_gradient) return true;
  if (cancelled()) return false;
  if (is_full_scale()) {
    if (want_hyper_gradient) {
      if (error) {
        *error =
            "hyperparameter gradients of the full-scale model are not available: its "
            "hyperparameters are fitted by the exact GP on a subsample "
            "(hyperparameter_subsample)";
      }
      return false;
    }
    ExactGradients(leverage, true, false, result);
    if (cancelled()) return false;  // the selected inversion may have stopped half-way
    FullScaleLowRankGradient(leverage, &result->leverage_gradient);
    return !cancelled();
  }
  if (samples_on_ranks() && options_.gradient != GradientMethod::kStochastic) {
    // ICNTL(30) returns the inverse's entries on rank 0 only, and B would have to come here.
    if (error) {
      *error =
          "exact gradients need the samples in this process; with the samples on the ranks use "
          "the stochastic gradient (GradientMethod::kStochastic, --gradient stochastic)";
    }
    return false;
  }
  if (options_.gradient == GradientMethod::kStochastic) {
    if (!StochasticGradients(leverage, want_leverage_gradient, want_hyper_gradient, result, error))
      return false;
  } else {
    ExactGradients(leverage, want_leverage_gradient, want_hyper_gradient, result);
  }
  return !cancelled();
}

}  // namespace levgp
