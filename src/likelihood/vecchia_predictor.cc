#include "levgp/likelihood/vecchia_predictor.h"

#include <omp.h>

#include <Eigen/Cholesky>
#include <algorithm>
#include <atomic>
#include <cmath>
#include <utility>

#include "kernels/parallel.h"
#include "levgp/likelihood/marginal_likelihood.h"

namespace levgp {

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
                               const std::function<bool()>& should_stop) const {
  const int q = static_cast<int>(test.rows());
  const int d = static_cast<int>(points_.rows());
  const int m = static_cast<int>(outputs_.cols());
  mean->setZero(q, m);
  if (variance) variance->resize(q);
  if (!exclude.empty() && static_cast<int>(exclude.size()) != q) {
    *error = "exclude needs one row per test point";
    return false;
  }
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
      *error = "the local covariance of test point " + std::to_string(failed.load()) +
               " and its neighbours is not positive definite";
      return false;
    }
  }
  return true;
}

}  // namespace levgp
