#include "levgp/likelihood/vecchia_predictor.h"

#include <omp.h>

#include <Eigen/Cholesky>
#include <algorithm>
#include <atomic>
#include <cmath>
#include <mutex>
#include <string>
#include <utility>

#include "kernels/parallel.h"
#include "levgp/likelihood/marginal_likelihood.h"
#include "levgp/linalg/rank_tasks.h"
#include "likelihood/rank_share.h"

namespace levgp {
namespace {

std::string LocalCovarianceFailure(int point) {
  return "the local covariance of test point " + std::to_string(point) +
         " and its neighbours is not positive definite";
}

// What every rank needs to predict its share of the test points.
struct Job {
  Eigen::MatrixXd inputs, outputs, test;
  Eigen::VectorXd leverage;
  Kernel kernel = Kernel::SquaredExponential(1.0, 1.0, 0.0);
  std::vector<int> settings;  // modulation, neighbours, threads, wants the variance
  std::vector<int> groups, exclude;
};

// Collective: rank 0's job on every rank.
void BroadcastJob(Job* job) {
  internal::BroadcastMatrix(&job->inputs);
  internal::BroadcastMatrix(&job->outputs);
  internal::BroadcastMatrix(&job->test);
  internal::BroadcastVector(&job->leverage);
  internal::BroadcastKernel(&job->kernel);
  BroadcastInts(&job->settings);
  BroadcastInts(&job->groups);
  BroadcastInts(&job->exclude);
}

// This rank's share of `test`: its rows, and their ids to exclude.
struct Part {
  int first, count;
  Eigen::MatrixXd test;
  std::vector<int> exclude;
};

Part PartOf(const Eigen::MatrixXd& test, const std::vector<int>& exclude) {
  const std::pair<int, int> range = internal::RankShare(static_cast<int>(test.rows()));
  const int count = range.second - range.first;
  Part part{range.first, count, test.middleRows(range.first, count), {}};
  if (!exclude.empty())
    part.exclude.assign(exclude.begin() + part.first, exclude.begin() + part.first + part.count);
  return part;
}

// Collective: every rank's predictions on rank 0 (mean row by row, then the variances, then the
// first failed point or -1), in rank order.
std::vector<double> GatherPart(const Eigen::MatrixXd& mean, const Eigen::VectorXd& variance,
                               int failed, std::vector<double>* variances,
                               std::vector<double>* failures) {
  std::vector<double> rows(static_cast<size_t>(mean.size()));
  Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
      rows.data(), mean.rows(), mean.cols()) = mean;
  std::vector<double> all = GatherValues(rows);
  *variances =
      GatherValues(std::vector<double>(variance.data(), variance.data() + variance.size()));
  *failures = GatherValues({static_cast<double>(failed)});
  return all;
}

// A worker's part of VecchiaPredictor::Predict (the steps of its rank-0 side, in order).
void PredictTask() {
  Job job;
  BroadcastJob(&job);
  VecchiaPredictor predictor(job.inputs, job.outputs, job.leverage, job.kernel,
                             static_cast<Modulation>(job.settings[0]), job.settings[1],
                             job.settings[2]);
  predictor.set_spread_over_ranks(false);
  if (!job.groups.empty()) predictor.set_groups(job.groups);
  const Part part = PartOf(job.test, job.exclude);
  Eigen::MatrixXd mean;
  Eigen::VectorXd variance;
  std::string error;
  int failed = -1;
  if (!predictor.Predict(part.test, part.exclude, &mean, job.settings[3] ? &variance : nullptr,
                         &error, {}, &failed))
    failed = part.first + std::max(0, failed);
  std::vector<double> variances, failures;
  GatherPart(mean, variance, failed, &variances, &failures);
}

constexpr int kPredictTask = 14;
[[maybe_unused]] const bool kRegistered = (RegisterRankTask(kPredictTask, &PredictTask), true);

}  // namespace

VecchiaPredictor::VecchiaPredictor(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
                                   const Eigen::VectorXd& leverage, const Kernel& kernel,
                                   Modulation modulation, int neighbours, int threads)
    : points_(inputs.transpose()),
      outputs_(outputs),
      leverage_(leverage),
      kernel_(kernel),
      modulation_(modulation),
      neighbours_(std::max(1, neighbours)),
      threads_(threads) {
  const Eigen::MatrixXd scaled = ScaledInputs(inputs, kernel);
  for (int i = 0; i < static_cast<int>(inputs.rows()); ++i) {
    if (leverage[i] == 0.0) continue;
    rows_.push_back(i);
    unit_leverage_ = unit_leverage_ && leverage[i] == 1.0;
  }
  Eigen::MatrixXd kept(static_cast<Eigen::Index>(rows_.size()), inputs.cols());
  for (size_t r = 0; r < rows_.size(); ++r)
    kept.row(static_cast<Eigen::Index>(r)) = scaled.row(rows_[r]);
  tree_ = std::make_unique<RadiusSearch>(kept);
}

VecchiaPredictor::~VecchiaPredictor() = default;

void VecchiaPredictor::set_groups(std::vector<int> groups) {
  groups_ = std::move(groups);
  std::vector<int> size;
  for (const int row : rows_) {
    const int g = groups_[row];
    if (g >= static_cast<int>(size.size())) size.resize(g + 1, 0);
    max_group_size_ = std::max(max_group_size_, ++size[g]);
  }
}

bool VecchiaPredictor::Predict(const Eigen::MatrixXd& test, const std::vector<int>& exclude,
                               Eigen::MatrixXd* mean, Eigen::VectorXd* variance, std::string* error,
                               const std::function<bool()>& should_stop, int* failed_point) const {
  if (!exclude.empty() && exclude.size() != static_cast<size_t>(test.rows())) {
    *error = "exclude needs one row per test point";
    return false;
  }
  if (!spread_over_ranks_ || !RankTasksReachOtherRanks())
    return PredictHere(test, exclude, mean, variance, error, should_stop, failed_point);
  // One collective sequence at a time: two threads of rank 0 would interleave their broadcasts.
  const std::lock_guard<std::mutex> lock(internal::RankShareMutex());
  StartRankTask(kPredictTask);
  Job job{points_.transpose(),
          outputs_,
          test,
          leverage_,
          kernel_,
          {static_cast<int>(modulation_), neighbours_, threads_, variance ? 1 : 0},
          groups_,
          exclude};
  BroadcastJob(&job);
  const Part part = PartOf(test, exclude);
  Eigen::MatrixXd part_mean;
  Eigen::VectorXd part_variance;
  std::string why;
  int failed = -1;
  bool ok = PredictHere(part.test, part.exclude, &part_mean, variance ? &part_variance : nullptr,
                        &why, should_stop, &failed);
  const bool stopped = !ok && why == kCancelledMessage;
  if (!ok && !stopped) failed = part.first + std::max(0, failed);
  std::vector<double> variances, failures;
  const std::vector<double> rows =
      GatherPart(part_mean, part_variance, stopped ? -1 : failed, &variances, &failures);
  if (stopped) {
    *error = kCancelledMessage;
    return false;
  }
  for (const double f : failures) {
    if (f < 0) continue;
    if (failed_point) *failed_point = static_cast<int>(f);
    *error = LocalCovarianceFailure(static_cast<int>(f));
    return false;
  }
  *mean = Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
      rows.data(), test.rows(), outputs_.cols());
  if (variance) *variance = Eigen::Map<const Eigen::VectorXd>(variances.data(), test.rows());
  return true;
}

bool VecchiaPredictor::PredictHere(const Eigen::MatrixXd& test, const std::vector<int>& exclude,
                                   Eigen::MatrixXd* mean, Eigen::VectorXd* variance,
                                   std::string* error, const std::function<bool()>& should_stop,
                                   int* failed_point) const {
  const int q = static_cast<int>(test.rows());
  const int d = static_cast<int>(points_.rows());
  const int m = static_cast<int>(outputs_.cols());
  mean->setZero(q, m);
  if (variance) variance->resize(q);
  const double prior = kernel_.signal_variance() * kernel_.Profile(0.0, d);
  if (rows_.empty()) {
    if (variance) variance->setConstant(prior);
    return true;
  }
  const double noise = kernel_.noise_variance();
  const Eigen::MatrixXd scaled_test = ScaledInputs(test, kernel_);
  const Eigen::MatrixXd test_points = test.transpose();
  // Batches bound the neighbour table's memory; should_stop is polled between them.
  constexpr int kBatch = 16384;
  const int wanted = neighbours_ + (exclude.empty() ? 0 : max_group_size_);
  std::atomic<int> failed{-1};
  for (int begin = 0; begin < q; begin += kBatch) {
    if (internal::AsksToStop(should_stop)) {
      *error = kCancelledMessage;
      return false;
    }
    const int count = std::min(kBatch, q - begin);
    const Eigen::MatrixXi nearest =
        tree_->NearestTo(scaled_test.middleRows(begin, count), wanted, threads_);
    const int team =
        internal::ThreadCount(threads_, static_cast<double>(count) * wanted * wanted * wanted);
#pragma omp parallel num_threads(team)
    {
      std::vector<int> members;
      Eigen::MatrixXd sigma;
      Eigen::VectorXd cross;
      Eigen::MatrixXd y;
#pragma omp for schedule(dynamic, 64)
      for (int r = 0; r < count; ++r) {
        if (failed.load(std::memory_order_relaxed) >= 0) continue;
        const int c = begin + r;
        members.clear();
        for (int e = 0; e < nearest.cols() && static_cast<int>(members.size()) < neighbours_; ++e) {
          const int row = rows_[nearest(r, e)];
          if (!exclude.empty() && (groups_.empty() ? row : groups_[row]) == exclude[c]) continue;
          members.push_back(row);
        }
        const int s = static_cast<int>(members.size());
        sigma.resize(s, s);
        cross.resize(s);
        y.resize(s, m);
        const double* x = test_points.col(c).data();
        for (int b = 0; b < s; ++b) {
          const double* xb = points_.col(members[b]).data();
          for (int a = b; a < s; ++a) {
            const double value = kernel_.Evaluate(points_.col(members[a]).data(), xb, d);
            sigma(a, b) = sigma(b, a) =
                a == b ? value + noise : PairModulation(members[a], members[b]) * value;
          }
          cross[b] = ToTest(members[b]) * kernel_.Evaluate(x, xb, d);
          y.row(b) = outputs_.row(members[b]);
        }
        const Eigen::LLT<Eigen::MatrixXd> factor(sigma);
        if (factor.info() != Eigen::Success) {
          failed.store(c);
          continue;
        }
        const Eigen::VectorXd solved = factor.solve(cross);
        mean->row(c) = solved.transpose() * y;
        if (variance) (*variance)[c] = std::max(0.0, prior - cross.dot(solved));
      }
    }
    if (failed.load() >= 0) {
      if (failed_point) *failed_point = failed.load();
      *error = LocalCovarianceFailure(failed.load());
      return false;
    }
  }
  return true;
}

}  // namespace levgp
