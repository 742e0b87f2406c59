#include "levgp/optim/binary_leverage_search.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <map>
#include <numeric>
#include <set>
#include <sstream>

#include "kernels/neighbour_conditional.h"
#include "kernels/parallel.h"
#include "levgp/optim/groups.h"
#include "optim/set_flip_gain.h"

namespace levgp {
namespace {

// The predictive quantities of one round at binary g (K block diagonal, S = {g = 1}, O = {g = 0}).
struct RoundState {
  Eigen::VectorXd inverse_diagonal;  // (K^-1)_kk
  Eigen::MatrixXd other_mean;        // n x m: sum_{j in other block} B_kj alpha_j
};

bool InS(const Eigen::VectorXd& g, int i) { return g[i] > 0.5; }

// The blocks S and O of g, and as target the block each sample is not in: for every sample, or
// for the candidates alone (the others are not asked for).
NeighbourQuery OtherBlocks(const Eigen::VectorXd& g, const std::vector<int>* candidates) {
  const int n = static_cast<int>(g.size());
  NeighbourQuery query;
  query.block.resize(n);
  for (int i = 0; i < n; ++i) query.block[i] = InS(g, i) ? 1 : 0;
  query.target.assign(n, -1);
  auto other = [&query](int i) { query.target[i] = static_cast<signed char>(1 - query.block[i]); };
  if (!candidates) {
    for (int i = 0; i < n; ++i) other(i);
  } else {
    for (int k : *candidates) other(k);
  }
  return query;
}

RoundState ComputeRoundState(const MarginalLikelihood& likelihood, const Eigen::VectorXd& g) {
  const KernelMatrix& matrix = likelihood.kernel_matrix();
  const Eigen::MatrixXd& alpha = likelihood.alpha();
  const int n = matrix.rows();
  RoundState state;
  state.other_mean = Eigen::MatrixXd::Zero(n, alpha.cols());
  // Only diag(K^-1) is needed here (the other block's variances are solves, see OtherVariances):
  // on the dense path that is one triangular inverse instead of the full K^-1 of two.
  state.inverse_diagonal = likelihood.InverseDiagonal();
  if (!likelihood.is_sparse()) {
    const Eigen::MatrixXd& B = matrix.dense_base();
    const int threads = internal::ThreadCount(matrix.threads(), 2.0 * n * n * alpha.cols());
#pragma omp parallel for schedule(static) num_threads(threads) if (threads > 1)
    for (int k = 0; k < n; ++k) {
      for (int j = 0; j < n; ++j) {
        if (InS(g, j) != InS(g, k)) state.other_mean.row(k) += B(k, j) * alpha.row(j);
      }
    }
    return state;
  }
  // Sparse path: sum_{j in the other block} B_kj alpha_j, where the rows of B live (on MUMPS,
  // each rank its own).
  NeighbourQuery query = OtherBlocks(g, nullptr);
  query.weights = alpha;
  NeighbourConditionals conditionals;
  likelihood.ConditionOnNeighbours(query, &conditionals);
  state.other_mean = std::move(conditionals.mean);
  return state;
}

// Predictive variance of y_k from the other block: B_kk + w2 - c^T K_other^-1 c.
Eigen::VectorXd OtherVariances(const MarginalLikelihood& likelihood, const Eigen::VectorXd& g,
                               const std::vector<int>& candidates) {
  const KernelMatrix& matrix = likelihood.kernel_matrix();
  const Kernel& kernel = likelihood.kernel();
  const int n = matrix.rows();
  const double w2 = kernel.noise_variance();
  const int c = static_cast<int>(candidates.size());
  Eigen::VectorXd variance(c);
  if (!likelihood.is_sparse()) {
    // K^-1 is block diagonal, so K^-1 times the masked column is K_other^-1 c on the other block;
    // solving with the factorisation costs what the product with a formed K^-1 did, without K^-1.
    // In blocks of candidates: all of them at once cost 2 n^2 c flops (half a minute at 5,000
    // samples with every sample a candidate) with no chance to stop, and n x c doubles. The
    // triangular solves treat every column on its own, so the blocks change no result.
    const Eigen::MatrixXd& B = matrix.dense_base();
    constexpr int kBlock = 512;
    for (int begin = 0; begin < c; begin += kBlock) {
      if (likelihood.StopRequested()) {
        variance.setConstant(std::numeric_limits<double>::quiet_NaN());
        return variance;
      }
      const int count = std::min(kBlock, c - begin);
      Eigen::MatrixXd masked = Eigen::MatrixXd::Zero(n, count);
      for (int a = 0; a < count; ++a) {
        const int k = candidates[begin + a];
        for (int j = 0; j < n; ++j)
          if (InS(g, j) != InS(g, k)) masked(j, a) = B(j, k);
      }
      const Eigen::MatrixXd solved = likelihood.factorization().Solve(masked);
      for (int a = 0; a < count; ++a) {
        const int k = candidates[begin + a];
        variance[begin + a] = B(k, k) + w2 - masked.col(a).dot(solved.col(a));
      }
    }
    return variance;
  }
  // Sparse path: condition on the neighbours of k inside the other block (Vecchia-like local
  // predictive; never below the exact variance).
  NeighbourQuery query = OtherBlocks(g, &candidates);
  query.weights.resize(n, 0);
  query.want_explained = true;
  NeighbourConditionals conditionals;
  likelihood.ConditionOnNeighbours(query, &conditionals);
  for (int a = 0; a < c; ++a) {
    const int k = candidates[a];
    variance[a] = conditionals.prior[k] + w2 - conditionals.explained[k];
  }
  return variance;
}

// Single-sample gains from a computed round state (FlipGains and the search share it, so a round
// computes diag(K^-1) once).
Eigen::VectorXd GainsFromState(const MarginalLikelihood& likelihood, const Eigen::VectorXd& g,
                               const RoundState& state, double lambda,
                               const std::vector<int>& candidates) {
  const Eigen::VectorXd other_variance = OtherVariances(likelihood, g, candidates);
  const RowMajorMatrix y = likelihood.outputs();
  const RowMajorMatrix alpha = likelihood.alpha();
  const RowMajorMatrix other_mean = state.other_mean;
  const int m = static_cast<int>(y.cols());
  Eigen::VectorXd gains(candidates.size());
  for (size_t a = 0; a < candidates.size(); ++a) {
    const int k = candidates[a];
    gains[a] = internal::MoveGain(y.row(k).data(), other_mean.row(k).data(), other_variance[a],
                                  alpha.row(k).data(), 1.0 / state.inverse_diagonal[k], m,
                                  InS(g, k) ? lambda : -lambda);
  }
  return gains;
}

// The flip units: the groups given to Search (ids in increasing order), or every sample alone,
// which needs no table (a vector per sample cost rank 0 about 40 bytes a sample at 10^6).
struct FlipUnits {
  std::vector<int> unit_of;               // grouped only
  std::vector<std::vector<int>> members;  // grouped only
  int count = 0;
  bool grouped() const { return !members.empty(); }
  int UnitOf(int i) const { return grouped() ? unit_of[i] : i; }
  int Size(int u) const { return grouped() ? static_cast<int>(members[u].size()) : 1; }
  template <typename Visit>
  void ForEach(int u, const Visit& visit) const {
    if (!grouped()) {
      visit(u);
      return;
    }
    for (int i : members[u]) visit(i);
  }
};

// The distinct balls {j : B_ij >= c sqrt(B_ii B_jj)} around every sample i, for correlations c of
// 0.88 and 0.61 (distance l/2 and l for the squared exponential), widened to whole units (tied
// groups move together), with at least two members.
std::vector<std::vector<int>> Balls(const KernelMatrix& matrix, const Kernel& kernel,
                                    const FlipUnits& units) {
  const int n = matrix.rows();
  const int d = static_cast<int>(matrix.inputs().cols());
  const RowMajorMatrix& points = matrix.points();
  std::vector<std::vector<int>> balls;
  std::set<std::vector<int>> seen;
  std::vector<double> diagonal(n);
  for (int j = 0; j < n; ++j)
    diagonal[j] = kernel.Evaluate(points.row(j).data(), points.row(j).data(), d);
  for (double correlation : {0.88, 0.61}) {
    for (int i = 0; i < n; ++i) {
      std::set<int> touched;
      for (int j = 0; j < n; ++j) {
        const double bij = kernel.Evaluate(points.row(i).data(), points.row(j).data(), d);
        if (bij >= correlation * std::sqrt(diagonal[i] * diagonal[j]))
          touched.insert(units.UnitOf(j));
      }
      std::vector<int> ball;
      for (int u : touched) units.ForEach(u, [&ball](int member) { ball.push_back(member); });
      std::sort(ball.begin(), ball.end());
      if (ball.size() >= 2 && seen.insert(ball).second) balls.push_back(std::move(ball));
    }
  }
  return balls;
}

// One call of BinaryLeverageSearch::Search past its checks: the state its steps share, and a
// method per step (NoiseStages, then BallSweeps, then Finish). A step that returns false ends the
// search, and Finish reports why (the error, or summary->cancelled).
class FlipSearch {
 public:
  using Clock = std::chrono::steady_clock;

  // Flip units: single samples, or the groups given to Search (ids in increasing order). A
  // group starts at the rounded mean of its members' rounded leverages.
  FlipSearch(double lambda, const BinaryLeverageSearch::Options& options,
             const std::vector<int>& groups, const FlipContinuation& from,
             MarginalLikelihood* likelihood, BinaryLeverageSearch::Summary* summary,
             Clock::time_point started, const Eigen::VectorXd& leverage)
      : options_(options),
        groups_(groups),
        from_(from),
        likelihood_(likelihood),
        summary_(summary),
        started_(started),
        n_(likelihood->num_samples()),
        m_(likelihood->num_outputs()),
        original_(likelihood->kernel()),
        points_(likelihood->kernel_matrix().points()),
        d_(static_cast<int>(points_.cols())),
        on_ranks_(likelihood->samples_on_ranks()),
        g_(leverage.unaryExpr([](double v) { return v > 0.5 ? 1.0 : 0.0; })),
        grouped_(!groups.empty()),
        lambda_(lambda) {
    units_.count = n_;
    if (grouped_) TieGroups();
  }

  // The noise stages: from the start noise down to the kernel's, greedy flip rounds at each.
  bool NoiseStages();
  // Ball inversion after the stages, and the objective at g again once it has moved.
  bool BallSweeps();
  // The kernel back to the original, the final objective and the summary; *leverage = g.
  void Finish(bool ok, Eigen::VectorXd* leverage);

 private:
  double Elapsed() const { return std::chrono::duration<double>(Clock::now() - started_).count(); }
  // The groups as flip units, each member of a group at the group's rounded mean.
  void TieGroups();
  // The search's own should_stop, or the likelihood's (LeveragedGP sets both): polled before every
  // round and between its factorisations and passes.
  bool Stop() const {
    if (options_.should_stop && options_.should_stop()) return true;
    return likelihood_->StopRequested();
  }
  // Records a stop request in the summary; true when there was one.
  bool Cancelled() {
    if (!Stop()) return false;
    summary_->cancelled = true;
    return true;
  }
  bool Objective(const Eigen::VectorXd& at, double* F, double* lml);
  void Flip(const std::vector<int>& batch, Eigen::VectorXd* at) const {
    for (int u : batch) units_.ForEach(u, [at](int i) { (*at)[i] = 1.0 - (*at)[i]; });
  }
  bool RoundGains(std::vector<int>* candidates, Eigen::VectorXd* gains);
  // Units interact when any two of their members covary through the base kernel beyond the
  // threshold (their flip gains then do not add).
  bool Covary(const double* x, const double* y, const Kernel& kernel) const {
    return std::abs(kernel.Evaluate(x, y, d_)) >
           options_.interaction_threshold * kernel.signal_variance();
  }
  bool Interact(int a, int b, const Kernel& kernel) const {
    bool found = false;
    units_.ForEach(a, [&](int i) {
      units_.ForEach(b, [&](int j) {
        found = found || Covary(points_.row(i).data(), points_.row(j).data(), kernel);
      });
    });
    return found;
  }
  bool FlipRounds(int stage);

  const BinaryLeverageSearch::Options& options_;
  const std::vector<int>& groups_;
  const FlipContinuation from_;
  MarginalLikelihood* const likelihood_;
  BinaryLeverageSearch::Summary* const summary_;
  const Clock::time_point started_;
  std::string error_;
  const int n_;
  const int m_;
  const Kernel original_;
  const RowMajorMatrix& points_;
  const int d_;
  // Samples on the MPI ranks: each round's candidates bring their inputs (BlockMoves).
  const bool on_ranks_;
  RowMajorMatrix candidate_points_;  // row t: candidate t's input
  Eigen::VectorXd g_;
  const bool grouped_;
  FlipUnits units_;
  const double lambda_;
  int stages_ = 1;
  double F_ = 0.0, lml_ = 0.0;
};

void FlipSearch::TieGroups() {
  std::map<int, int> index;
  for (int i = 0; i < n_; ++i) index.emplace(groups_[i], 0);
  int next = 0;
  for (auto& entry : index) entry.second = next++;
  units_.unit_of.resize(n_);
  units_.members.resize(index.size());
  for (int i = 0; i < n_; ++i) {
    units_.unit_of[i] = index[groups_[i]];
    units_.members[units_.unit_of[i]].push_back(i);
  }
  for (const std::vector<int>& unit : units_.members) {
    double ones = 0.0;
    for (int i : unit) ones += g_[i];
    const double tied = 2.0 * ones >= static_cast<double>(unit.size()) ? 1.0 : 0.0;
    for (int i : unit) g_[i] = tied;
  }
  units_.count = static_cast<int>(units_.members.size());
  summary_->units = units_.count;
}

bool FlipSearch::Objective(const Eigen::VectorXd& at, double* F, double* lml) {
  LikelihoodEvaluation e;
  if (!likelihood_->Evaluate(at, false, false, &e, &error_)) return false;
  *lml = e.log_marginal_likelihood;
  *F = -e.log_marginal_likelihood + lambda_ * static_cast<double>((at.array() < 0.5).count());
  return true;
}

// Units `candidates` (flip units) and their gains dF at g for this round. Single samples: a cheap
// screen, then the single-sample gains of the survivors. Groups: the exact set gain of every
// group. False (with `error_`) when the sparse round failed or was stopped.
bool FlipSearch::RoundGains(std::vector<int>* candidates, Eigen::VectorXd* gains) {
  candidates->clear();
  if (grouped_) {
    candidates->resize(units_.count);
    std::iota(candidates->begin(), candidates->end(), 0);
    *gains = internal::SetFlipGain(*likelihood_, g_).ObjectiveChanges(units_.members, lambda_);
    return true;
  }
  const Kernel& kernel = likelihood_->kernel();
  if (likelihood_->is_sparse()) {
    // Where the rows live (on MUMPS: each rank its own; only the samples worth moving return).
    BlockMoveQuery query;
    query.lambda = lambda_;
    query.below = -1e-9 * (1.0 + std::abs(F_));  // the rounds' tolerance: no other gain is used
    BlockMoves moves;
    if (!likelihood_->ScoreBlockMoves(query, &moves, &error_)) return false;
    // The inputs are on the ranks: the candidates came with theirs.
    if (on_ranks_) candidate_points_ = moves.coordinates;
    *candidates = std::move(moves.samples);
    *gains = std::move(moves.gains);
    return true;
  }
  // Cheap screen (MoveGainBound); only samples whose bound is negative get the exact variance.
  const RoundState state = ComputeRoundState(*likelihood_, g_);
  const RowMajorMatrix y = likelihood_->outputs();
  const RowMajorMatrix alpha = likelihood_->alpha();
  const RowMajorMatrix other_mean = state.other_mean;
  for (int k = 0; k < n_; ++k) {
    const double bound =
        internal::MoveGainBound(y.row(k).data(), other_mean.row(k).data(), alpha.row(k).data(),
                                1.0 / state.inverse_diagonal[k], m_, kernel.noise_variance(),
                                kernel.signal_variance(), InS(g_, k) ? lambda_ : -lambda_);
    if (bound < 0.0) candidates->push_back(k);
  }
  if (!candidates->empty()) *gains = GainsFromState(*likelihood_, g_, state, lambda_, *candidates);
  return true;
}

// Greedy rounds at the likelihood's current kernel, from g, until no flip lowers F.
bool FlipSearch::FlipRounds(int stage) {
  const Kernel& kernel = likelihood_->kernel();
  for (int round = 0; round < options_.max_rounds; ++round) {
    if (Cancelled()) return true;
    ++summary_->rounds;
    std::vector<int> candidates;
    Eigen::VectorXd gains;
    const bool scored = RoundGains(&candidates, &gains);
    // The gains of a stopped pass are NaN, which must not reach the sort.
    if (Cancelled()) return true;
    if (!scored) return false;
    if (candidates.empty()) break;
    std::vector<int> order(candidates.size());
    std::iota(order.begin(), order.end(), 0);
    std::sort(order.begin(), order.end(), [&gains](int a, int b) { return gains[a] < gains[b]; });
    const double tolerance = 1e-9 * (1.0 + std::abs(F_));
    if (!(gains[order[0]] < -tolerance)) break;
    // A batch of the best flips whose units do not interact through the base kernel.
    std::vector<int> batch, batch_at;  // the units, and where they are among the candidates
    for (int a : order) {
      if (!(gains[a] < -tolerance)) break;
      const int u = candidates[a];
      bool independent = true;
      for (size_t t = 0; t < batch.size(); ++t) {
        // On the ranks units are single samples, and candidate a's input is row a.
        const bool interacting = on_ranks_
                                     ? Covary(candidate_points_.row(a).data(),
                                              candidate_points_.row(batch_at[t]).data(), kernel)
                                     : Interact(u, batch[t], kernel);
        if (interacting) {
          independent = false;
          break;
        }
      }
      if (independent) {
        batch.push_back(u);
        batch_at.push_back(a);
      }
    }
    Eigen::VectorXd trial = g_;
    Flip(batch, &trial);
    double F_trial, lml_trial;
    bool accepted = Objective(trial, &F_trial, &lml_trial) && F_trial < F_ - tolerance;
    if (!accepted && Cancelled()) return true;
    if (!accepted && batch.size() > 1) {
      ++summary_->rejected_batches;
      batch.erase(batch.begin() + 1, batch.end());  // shrink only: resize warns in GCC 12
      trial = g_;
      Flip(batch, &trial);
      accepted = Objective(trial, &F_trial, &lml_trial) && F_trial < F_ - tolerance;
    }
    if (!accepted && Cancelled()) return true;
    if (!accepted) {
      // The best predicted flip does not lower F (possible only with the local variance of the
      // sparse path, or by rounding): stop here rather than cycle. F and lml are still g's; the
      // factorisation is the trial's, but every caller refactorises at g before using it (the
      // next stage's kernel, a ball sweep, the final evaluation), which at 10^6 samples saves a
      // factorisation per stage.
      return true;
    }
    g_ = trial;
    F_ = F_trial;
    lml_ = lml_trial;
    for (int u : batch) summary_->flips += units_.Size(u);
    summary_->objective_trace.push_back(F_);
    if (options_.progress)
      options_.progress(stage, round, F_, static_cast<int>((g_.array() < 0.5).count()), Elapsed());
    if (options_.on_round) options_.on_round(g_, stage);
  }
  return true;
}

bool FlipSearch::NoiseStages() {
  const double w_final = original_.noise_variance();
  const double w_start =
      from_.start_noise > 0.0
          ? from_.start_noise
          : std::max(options_.initial_noise_share * likelihood_->OutputVariance(), w_final);
  stages_ = w_start != w_final ? options_.noise_stages : 1;
  bool ok = true;
  const int first_stage = std::min(from_.first_stage, stages_ - 1);
  for (int stage = first_stage; stage < stages_ && ok && !summary_->cancelled; ++stage) {
    Kernel kernel = original_;
    if (stages_ > 1) {
      const double t = static_cast<double>(stage) / (stages_ - 1);
      kernel.set_noise_variance(std::exp((1.0 - t) * std::log(w_start) + t * std::log(w_final)));
    }
    if (stage == stages_ - 1) kernel = original_;  // exactly the kernel's noise at the end
    likelihood_->SetKernel(kernel);
    if (!Objective(g_, &F_, &lml_)) {
      ok = false;
      break;
    }
    if (stage == first_stage) summary_->initial_objective = F_;
    ok = FlipRounds(stage);
  }
  return ok;
}

// Ball inversion: groups of nearby outliers vouch for each other, so no single flip removes any of
// them (each would be explained by its neighbours); inverting every label in a small ball around a
// sample can. Every ball is scored by its exact set gain (SetFlipGain, mixed balls included) from
// one factorisation per sweep, and only the chosen ball is evaluated. (They read B in this
// process: not with the samples on the ranks.)
bool FlipSearch::BallSweeps() {
  const bool run = !summary_->cancelled && n_ <= options_.max_ball_samples &&
                   options_.max_ball_sweeps > 0 && !on_ranks_;
  if (!run) return true;
  bool ok = true;
  const std::vector<std::vector<int>> balls =
      Balls(likelihood_->kernel_matrix(), original_, units_);
  for (int sweep = 0; sweep < options_.max_ball_sweeps && ok && !summary_->cancelled; ++sweep) {
    if (Cancelled()) break;
    if (balls.empty()) break;
    // The factorisation must be the one at g (a rejected trial leaves it elsewhere).
    if (!Objective(g_, &F_, &lml_)) {
      ok = false;
      break;
    }
    const Eigen::VectorXd gains =
        internal::SetFlipGain(*likelihood_, g_).ObjectiveChanges(balls, lambda_);
    if (Cancelled()) break;
    std::vector<int> order(balls.size());
    std::iota(order.begin(), order.end(), 0);
    std::sort(order.begin(), order.end(), [&gains](int a, int b) { return gains[a] < gains[b]; });
    const double tolerance = 1e-9 * (1.0 + std::abs(F_));
    // The gains are exact, so the best ball nearly always verifies; a few more tries cover
    // rounding (or jitter) near ties.
    constexpr int kTries = 3;
    bool moved = false;
    for (int t = 0; t < kTries && t < static_cast<int>(order.size()); ++t) {
      const int b = order[t];
      if (!(gains[b] < -tolerance)) break;
      Eigen::VectorXd trial = g_;
      for (int j : balls[b]) trial[j] = 1.0 - trial[j];
      double F_trial, lml_trial;
      if (!Objective(trial, &F_trial, &lml_trial)) {
        ok = false;
        break;
      }
      if (F_trial < F_ - tolerance) {
        g_ = trial;
        F_ = F_trial;
        lml_ = lml_trial;
        moved = true;
        break;
      }
    }
    if (!moved || !ok) break;
    ++summary_->ball_moves;
    summary_->objective_trace.push_back(F_);
    ok = FlipRounds(stages_);
  }
  if (ok && !summary_->cancelled) ok = Objective(g_, &F_, &lml_);
  return ok;
}

void FlipSearch::Finish(bool ok, Eigen::VectorXd* leverage) {
  // A factorisation refused by the stop request fails the objective: that is a cancellation too.
  if (!ok) Cancelled();
  likelihood_->SetKernel(original_);
  if (ok && !summary_->cancelled) ok = Objective(g_, &F_, &lml_);
  if (!ok) Cancelled();
  *leverage = g_;
  summary_->success = ok && !summary_->cancelled;
  summary_->message = summary_->cancelled ? kCancelledMessage
                      : ok                ? "no flip lowers the objective"
                                          : error_;
  summary_->final_objective = F_;
  summary_->final_log_marginal_likelihood = lml_;
  summary_->flagged = static_cast<int>((g_.array() < 0.5).count());
  summary_->seconds = Elapsed();
}

}  // namespace

BinaryLeverageSearch::BinaryLeverageSearch() : lambda_(kDefaultLambda), options_(Options()) {}
BinaryLeverageSearch::BinaryLeverageSearch(double lambda) : lambda_(lambda), options_(Options()) {}

bool BinaryLeverageSearch::Options::IsValid(std::string* error) const {
  auto fail = [error](const std::string& what) {
    if (error) *error = what;
    return false;
  };
  if (noise_stages < 1) return fail("noise_stages must be >= 1");
  if (!(initial_noise_share > 0.0)) return fail("initial_noise_share must be positive");
  if (!(interaction_threshold >= 0.0)) return fail("interaction_threshold must be >= 0");
  if (max_rounds < 1) return fail("max_rounds must be >= 1");
  return true;
}

std::string BinaryLeverageSearch::Summary::BriefReport() const {
  std::ostringstream s;
  s << "Binary search: " << (success ? "converged" : "failed") << " (" << message << "), " << rounds
    << " rounds, " << flips << " flips";
  if (units > 0) s << " (" << units << " groups)";
  s << ", objective " << initial_objective << " -> " << final_objective << ", " << flagged
    << " flagged, " << seconds << " s";
  return s.str();
}

Eigen::VectorXd BinaryLeverageSearch::FlipGains(const MarginalLikelihood& likelihood,
                                                const Eigen::VectorXd& leverage, double lambda,
                                                const std::vector<int>& candidates) {
  return GainsFromState(likelihood, leverage, ComputeRoundState(likelihood, leverage), lambda,
                        candidates);
}

Eigen::VectorXd BinaryLeverageSearch::SetFlipGains(const MarginalLikelihood& likelihood,
                                                   const Eigen::VectorXd& leverage, double lambda,
                                                   const std::vector<std::vector<int>>& sets) {
  return internal::SetFlipGain(likelihood, leverage).ObjectiveChanges(sets, lambda);
}

void BinaryLeverageSearch::Search(MarginalLikelihood* likelihood, Eigen::VectorXd* leverage,
                                  Summary* summary, const std::vector<int>& groups,
                                  const FlipContinuation& from) const {
  const auto started = std::chrono::steady_clock::now();
  *summary = Summary();
  std::string error;
  if (!(lambda_ >= 0.0) || !std::isfinite(lambda_)) error = "lambda must be finite and >= 0";
  if (from.first_stage < 0) error = "first_stage must be >= 0";
  if (!error.empty() || !options_.IsValid(&error)) {
    summary->message = "invalid options: " + error;
    return;
  }
  const int n = likelihood->num_samples();
  if (!CheckGroups(groups, n, &summary->message)) return;
  if (leverage->size() != n) {
    summary->message = "leverage has " + std::to_string(leverage->size()) + " entries for " +
                       std::to_string(n) + " samples";
    return;
  }
  if (!groups.empty() && likelihood->samples_on_ranks()) {
    summary->message = "groups need the samples in this process (their set gains read B here)";
    return;
  }
  FlipSearch search(lambda_, options_, groups, from, likelihood, summary, started, *leverage);
  bool ok = search.NoiseStages();
  if (ok) ok = search.BallSweeps();
  search.Finish(ok, leverage);
}

}  // namespace levgp
