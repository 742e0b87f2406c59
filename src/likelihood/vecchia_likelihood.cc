#include "levgp/likelihood/vecchia_likelihood.h"

#include <omp.h>

#include <Eigen/Cholesky>
#include <algorithm>
#include <atomic>
#include <cmath>
#include <mutex>
#include <utility>
#include <vector>

#include "kernels/parallel.h"
#include "levgp/likelihood/marginal_likelihood.h"
#include "levgp/linalg/rank_tasks.h"
#include "likelihood/rank_share.h"

namespace levgp {
namespace {

constexpr double kLogTwoPi = 1.8378770664093454836;
// Samples between polls of should_stop, and the block of the static schedule.
constexpr int kBlock = 512;

// One thread's reusable matrices and the sums of the block it is on.
struct Scratch {
  // sigma: the local covariance, then its Cholesky factor in place; base and distance: k_psd and
  // r of each pair (lower triangle).
  Eigen::MatrixXd sigma, base, distance, z, a;
  Eigen::VectorXd u;
  std::vector<int> set;
  double log_likelihood = 0.0;
  Eigen::VectorXd hyper_gradient;
  bool failed = false;
  std::vector<double> pair_gradient, difference;
  Eigen::VectorXd weighted_a;
  Eigen::RowVectorXd r;
};

// log p(y_i | y_N) of one sample and its neighbours (the top of vecchia_likelihood.h), added to
// the block's sums in *s, with the requested gradients; the leverage gradient's terms of the set
// (the neighbours', then the sample's) go to terms[0 .. count]. A local covariance that is not
// positive definite sets s->failed.
struct LocalConditional {
  const Kernel& kernel;
  const Eigen::MatrixXd& scaled;  // d x n, in the kernel's units
  const Eigen::MatrixXd& outputs;
  const ModulationTable& table;
  bool unit_leverage;
  bool want_leverage_gradient;
  bool want_hyper_gradient;

  void Add(const int* neighbours, int count, int sample, Scratch* scratch, double* terms) const {
    Scratch& s = *scratch;
    const int d = static_cast<int>(scaled.rows());
    const int m = static_cast<int>(outputs.cols());
    const int num_hyper = kernel.NumHyperparameters();
    const double noise = kernel.noise_variance();
    const double signal = kernel.signal_variance();
    // S: the neighbours, then the sample itself.
    const int t = count + 1;
    std::vector<double>& pair_gradient = s.pair_gradient;
    std::vector<double>& difference = s.difference;
    Eigen::VectorXd& weighted_a = s.weighted_a;
    Eigen::RowVectorXd& r = s.r;
    s.set.assign(neighbours, neighbours + count);
    s.set.push_back(sample);
    s.sigma.resize(t, t);
    s.base.resize(t, t);
    s.distance.resize(t, t);
    for (int b = 0; b < t; ++b) {
      const double* xb = scaled.col(s.set[b]).data();
      s.base(b, b) = signal * kernel.Profile(0.0, d);
      s.distance(b, b) = 0.0;
      s.sigma(b, b) = s.base(b, b) + noise;
      for (int a = b + 1; a < t; ++a) {
        const double* xa = scaled.col(s.set[a]).data();
        double s2 = 0.0;
        for (int k = 0; k < d; ++k) s2 += (xa[k] - xb[k]) * (xa[k] - xb[k]);
        const double distance = std::sqrt(s2);
        const double value = signal * kernel.Profile(distance, d);
        s.distance(a, b) = distance;
        s.base(a, b) = value;
        s.sigma(a, b) = unit_leverage ? value : table.Value(s.set[a], s.set[b]) * value;
      }
    }
    // In place: the lower triangle of sigma becomes L.
    Eigen::LLT<Eigen::Ref<Eigen::MatrixXd>> factor(s.sigma);
    if (factor.info() != Eigen::Success) {
      s.failed = true;
      return;
    }
    const auto L = s.sigma.triangularView<Eigen::Lower>();
    s.z.resize(t, m);
    for (int a = 0; a < t; ++a) s.z.row(a) = outputs.row(s.set[a]);
    // z = L^-1 y_S; the last row is r / sqrt(v).
    L.solveInPlace(s.z);
    const double root_v = s.sigma(count, count);
    if (!(root_v > 0.0) || !std::isfinite(root_v)) {
      s.failed = true;
      return;
    }
    s.log_likelihood +=
        -0.5 * m * kLogTwoPi - m * std::log(root_v) - 0.5 * s.z.row(count).squaredNorm();
    if (!want_leverage_gradient && !want_hyper_gradient) return;
    const double v = root_v * root_v;
    // u = [-b; 1], b = L_N^-T l; a_o = L_N^-T z_N,o (padded with 0).
    s.u.resize(t);
    s.a.setZero(t, m);
    if (count > 0) {
      const auto L_N =
          s.sigma.topLeftCorner(count, count).triangularView<Eigen::Lower>().transpose();
      s.u.head(count) = -s.sigma.row(count).head(count).transpose();
      L_N.solveInPlace(s.u.head(count));
      s.a.topRows(count) = s.z.topRows(count);
      L_N.solveInPlace(s.a.topRows(count));
    }
    s.u[count] = 1.0;
    r = s.z.row(count) * root_v;
    // W = w u^T + u w^T + c u u^T with w = sum_o (r_o / v) a_o, c = sum_o r_o^2 / v^2 - m / v;
    // its entries are formed where they are used.
    weighted_a.noalias() = s.a * (r.transpose() / v);
    const double c = r.squaredNorm() / (v * v) - m / v;
    auto W = [&](int a, int b) {
      return weighted_a[a] * s.u[b] + s.u[a] * weighted_a[b] + c * s.u[a] * s.u[b];
    };
    if (want_hyper_gradient) {
      double trace = 0.0;
      for (int b = 0; b < t; ++b) {
        const double* xb = scaled.col(s.set[b]).data();
        const double w_bb = W(b, b);
        trace += w_bb;
        // The diagonal: r = 0, only g2's derivative (the value itself).
        s.hyper_gradient[0] += 0.5 * w_bb * s.base(b, b);
        for (int a = b + 1; a < t; ++a) {
          const double* xa = scaled.col(s.set[a]).data();
          for (int k = 0; k < d; ++k) difference[k] = xa[k] - xb[k];
          kernel.GradientAtScaledDifference(difference.data(), s.distance(a, b), d, s.base(a, b),
                                            pair_gradient.data());
          // Off the diagonal the pair counts twice (W and Sigma symmetric), times the 1/2.
          const double weight = unit_leverage ? W(a, b) : W(a, b) * table.Value(s.set[a], s.set[b]);
          for (int h = 0; h + 1 < num_hyper; ++h) s.hyper_gradient[h] += weight * pair_gradient[h];
        }
      }
      s.hyper_gradient[num_hyper - 1] += 0.5 * noise * trace;
    }
    if (want_leverage_gradient) {
      for (int a = 0; a < t; ++a) {
        double sum = 0.0;
        for (int b = 0; b < t; ++b) {
          if (b == a) continue;
          const double base = a > b ? s.base(a, b) : s.base(b, a);
          sum += W(a, b) * table.Derivative(s.set[a], s.set[b]) * base;
        }
        terms[a] = sum;
      }
    }
  }
};

// What one evaluation asks of the conditionals, the same on every rank.
struct Request {
  Kernel kernel;
  Modulation modulation;
  Eigen::VectorXd leverage;
  bool want_leverage_gradient;
  bool want_hyper_gradient;
  int threads;
};

// A share of the conditionals' results: per block, the log likelihood and the hyperparameter
// gradient (1 + h values, each summed in position order within the block); per position, the
// leverage gradient's terms of its set (size(p) + 1 values, at offsets[p] + p). Blocks of fixed
// size summed in block order make the result the same to the bit for any thread or rank count.
struct Share {
  std::vector<double> block_sums;
  std::vector<double> terms;
  int failed_position = -1;
  bool stopped = false;
};

// The conditionals of positions in blocks [first_block, last_block).
template <typename Stop>
void EvaluateBlocks(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
                    const NeighbourSets& sets, const Request& request, int first_block,
                    int last_block, Stop&& should_stop, Share* share) {
  const Kernel& kernel = request.kernel;
  const int n = static_cast<int>(inputs.rows());
  const int d = static_cast<int>(inputs.cols());
  const int num_hyper = kernel.NumHyperparameters();
  const int width = 1 + (request.want_hyper_gradient ? num_hyper : 0);
  const ModulationTable table(request.modulation, request.leverage);
  // The points in the kernel's units, d x n: r is a plain Euclidean distance there.
  const Eigen::MatrixXd scaled = (ScaledInputs(inputs, kernel) / kernel.Length()).transpose();
  // Every leverage 1 (a hyperparameter fit of the inliers): M = 1 and dM = 0 everywhere.
  const LocalConditional conditional{kernel,
                                     scaled,
                                     outputs,
                                     table,
                                     (request.leverage.array() == 1.0).all(),
                                     request.want_leverage_gradient,
                                     request.want_hyper_gradient};
  const int count = std::max(0, last_block - first_block);
  const int first = std::min(n, first_block * kBlock);
  const int last = std::min(n, last_block * kBlock);
  share->block_sums.assign(static_cast<size_t>(count) * width, 0.0);
  const std::int64_t base = sets.offsets[first] + first;
  share->terms.assign(
      request.want_leverage_gradient ? static_cast<size_t>(sets.offsets[last] + last - base) : 0,
      0.0);
  const double max_set = (n > 1 ? sets.size(n - 1) : 0) + 1.0;
  const int team =
      internal::ThreadCount(request.threads, (last - first) * max_set * max_set * max_set);
  std::vector<Scratch> scratch(team);
  std::vector<int> failed(count, -1);
  internal::ParallelStop stop(should_stop);
#pragma omp parallel num_threads(team)
  {
    Scratch& s = scratch[omp_get_thread_num()];
    s.hyper_gradient = Eigen::VectorXd::Zero(num_hyper);
    s.pair_gradient.resize(std::max(1, num_hyper - 1));
    s.difference.resize(d);
#pragma omp for schedule(static, 1)
    for (int b = 0; b < count; ++b) {
      if (stop()) continue;
      const int block = first_block + b;
      s.log_likelihood = 0.0;
      s.hyper_gradient.setZero();
      s.failed = false;
      const int end = std::min(n, (block + 1) * kBlock);
      for (int p = block * kBlock; p < end; ++p) {
        double* terms =
            share->terms.empty() ? nullptr : share->terms.data() + (sets.offsets[p] + p - base);
        conditional.Add(sets.begin(p), sets.size(p), sets.order[p], &s, terms);
        if (s.failed) {
          failed[b] = p;
          break;
        }
      }
      double* sums = share->block_sums.data() + static_cast<size_t>(b) * width;
      sums[0] = s.log_likelihood;
      for (int h = 0; h + 1 < width; ++h) sums[1 + h] = s.hyper_gradient[h];
    }
  }
  share->stopped = stop.stopped();
  for (int b = 0; b < count && share->failed_position < 0; ++b) share->failed_position = failed[b];
}

// Collective: rank 0's problem on every rank (the workers keep the last one, by id).
void BroadcastProblem(Eigen::MatrixXd* inputs, Eigen::MatrixXd* outputs, NeighbourSets* sets) {
  internal::BroadcastMatrix(inputs);
  internal::BroadcastMatrix(outputs);
  BroadcastInts(&sets->order);
  BroadcastInts(&sets->members);
  std::vector<int> sizes;
  if (RankIndex() == 0)
    for (int p = 0; p < sets->num_samples(); ++p) sizes.push_back(sets->size(p));
  BroadcastInts(&sizes);
  if (RankIndex() == 0) return;
  sets->offsets.assign(sizes.size() + 1, 0);
  for (size_t p = 0; p < sizes.size(); ++p) sets->offsets[p + 1] = sets->offsets[p] + sizes[p];
}

// Collective: rank 0's request on every rank.
void BroadcastRequest(Request* request) {
  internal::BroadcastKernel(&request->kernel);
  std::vector<int> flags = {static_cast<int>(request->modulation),
                            request->want_leverage_gradient ? 1 : 0,
                            request->want_hyper_gradient ? 1 : 0, request->threads};
  BroadcastInts(&flags);
  request->modulation = static_cast<Modulation>(flags[0]);
  request->want_leverage_gradient = flags[1] != 0;
  request->want_hyper_gradient = flags[2] != 0;
  request->threads = flags[3];
  internal::BroadcastVector(&request->leverage);
}

// Collective: every rank's share on rank 0, in rank order (= block order); empty elsewhere.
Share GatherShares(const Share& mine) {
  Share all;
  all.block_sums = GatherValues(mine.block_sums);
  all.terms = GatherValues(mine.terms);
  const std::vector<double> failed = GatherValues({static_cast<double>(mine.failed_position)});
  for (const double f : failed)
    if (f >= 0 && all.failed_position < 0) all.failed_position = static_cast<int>(f);
  all.stopped = mine.stopped;  // only rank 0 can be asked to stop
  return all;
}

int& LastProblemSent() {
  static int id = -1;
  return id;
}

std::atomic<int> g_next_problem_id{0};

// A worker's part of VecchiaLikelihood::Evaluate (the steps of its rank-0 side, in order).
void EvaluateTask() {
  static Eigen::MatrixXd inputs, outputs;
  static NeighbourSets sets;
  long long send = 0;
  BroadcastValue(&send);
  if (send) BroadcastProblem(&inputs, &outputs, &sets);
  Request request{
      Kernel::SquaredExponential(1.0, 1.0, 0.0), Modulation::kSmooth, {}, false, false, 0};
  BroadcastRequest(&request);
  const int blocks = (static_cast<int>(inputs.rows()) + kBlock - 1) / kBlock;
  const std::pair<int, int> range = internal::RankShare(blocks);
  Share share;
  EvaluateBlocks(
      inputs, outputs, sets, request, range.first, range.second, [] { return false; }, &share);
  GatherShares(share);
}

constexpr int kEvaluateTask = 13;
[[maybe_unused]] const bool kRegistered = (RegisterRankTask(kEvaluateTask, &EvaluateTask), true);

}  // namespace

bool VecchiaOptions::IsValid(std::string* error) const {
  if (neighbours < 0) {
    *error = "neighbours must be >= 0";
    return false;
  }
  if (prediction_neighbours < 1) {
    *error = "prediction_neighbours must be >= 1";
    return false;
  }
  if (threads < 0) {
    *error = "threads must be >= 0";
    return false;
  }
  return true;
}

VecchiaLikelihood::VecchiaLikelihood(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
                                     const Kernel& kernel, Modulation modulation,
                                     const VecchiaOptions& options)
    : inputs_(inputs),
      points_(inputs.transpose()),
      outputs_(outputs),
      kernel_(kernel),
      modulation_(modulation),
      options_(options) {
  Reorder();
}

void VecchiaLikelihood::Reorder() {
  problem_id_ = g_next_problem_id++;
  const Eigen::MatrixXd scaled = ScaledInputs(inputs_, kernel_);
  sets_ = NearestPreviousNeighbours(scaled, OrderSamples(scaled, options_.ordering, options_.seed),
                                    options_.neighbours, options_.threads);
}

bool VecchiaLikelihood::SetKernel(const Kernel& kernel, std::string* error) {
  std::string why;
  if (!kernel.IsValid(static_cast<int>(inputs_.cols()), &why)) {
    if (error) *error = why;
    return false;
  }
  kernel_ = kernel;
  return true;
}

bool VecchiaLikelihood::StopRequested() const { return internal::AsksToStop(options_.should_stop); }

bool VecchiaLikelihood::Evaluate(const Eigen::VectorXd& leverage, bool want_leverage_gradient,
                                 bool want_hyper_gradient, LikelihoodEvaluation* result,
                                 std::string* error) {
  *result = LikelihoodEvaluation();
  const int n = num_samples();
  const int d = static_cast<int>(inputs_.cols());
  const int num_hyper = kernel_.NumHyperparameters();
  std::string why;
  if (leverage.size() != n) {
    *error = "leverage has " + std::to_string(leverage.size()) + " entries for " +
             std::to_string(n) + " samples";
    return false;
  }
  if (outputs_.rows() != n) {
    *error = "outputs and inputs have different numbers of rows";
    return false;
  }
  if (!options_.IsValid(&why) || !kernel_.IsValid(d, &why)) {
    *error = why;
    return false;
  }
  ++evaluations_;
  Request request{
      kernel_,         modulation_, leverage, want_leverage_gradient, want_hyper_gradient,
      options_.threads};
  const int blocks = (n + kBlock - 1) / kBlock;
  auto poll = [this] { return StopRequested(); };
  Share share;
  if (options_.spread_over_ranks && RankTasksReachOtherRanks()) {
    // One collective sequence at a time: two threads of rank 0 would interleave their broadcasts.
    const std::lock_guard<std::mutex> lock(internal::RankShareMutex());
    StartRankTask(kEvaluateTask);
    long long send = LastProblemSent() != problem_id_ ? 1 : 0;
    BroadcastValue(&send);
    if (send) BroadcastProblem(&inputs_, &outputs_, &sets_);
    LastProblemSent() = problem_id_;
    BroadcastRequest(&request);
    const std::pair<int, int> range = internal::RankShare(blocks);
    EvaluateBlocks(inputs_, outputs_, sets_, request, range.first, range.second, poll, &share);
    share = GatherShares(share);
  } else {
    EvaluateBlocks(inputs_, outputs_, sets_, request, 0, blocks, poll, &share);
  }
  if (share.stopped) {
    *error = kCancelledMessage;
    return false;
  }
  if (share.failed_position >= 0) {
    *error = "the local covariance of sample " +
             std::to_string(sets_.order[share.failed_position]) +
             " and its neighbours is not positive definite (noise variance " +
             std::to_string(kernel_.noise_variance()) + ")";
    return false;
  }
  const int width = 1 + (want_hyper_gradient ? num_hyper : 0);
  double total = 0.0;
  Eigen::VectorXd hyper = Eigen::VectorXd::Zero(width - 1);
  for (size_t at = 0; at < share.block_sums.size(); at += width) {
    total += share.block_sums[at];
    for (int h = 0; h + 1 < width; ++h) hyper[h] += share.block_sums[at + 1 + h];
  }
  if (!std::isfinite(total)) {
    *error = "the nearest-neighbour likelihood is not finite";
    return false;
  }
  result->log_marginal_likelihood = total;
  if (want_hyper_gradient) result->log_hyper_gradient = hyper;
  if (want_leverage_gradient) {
    // In position order: each entry's terms are added in one order whatever the team.
    result->leverage_gradient = Eigen::VectorXd::Zero(n);
    const double* terms = share.terms.data();
    for (int p = 0; p < n; ++p) {
      const int count = sets_.size(p);
      for (int a = 0; a < count; ++a) result->leverage_gradient[sets_.begin(p)[a]] += *terms++;
      result->leverage_gradient[sets_.order[p]] += *terms++;
    }
  }
  return true;
}

}  // namespace levgp
