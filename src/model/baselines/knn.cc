// LfD-kNN: k nearest neighbours, k chosen by leave-one-out (docs/baselines.md).
#include <algorithm>
#include <memory>
#include <nanoflann.hpp>
#include <vector>

#include "model/baselines.h"
#include "model/baselines/common.h"

namespace levgp {
namespace internal {
namespace {

class PointCloud {
 public:
  explicit PointCloud(const Eigen::MatrixXd* points) : points_(points) {}
  size_t kdtree_get_point_count() const { return static_cast<size_t>(points_->rows()); }
  double kdtree_get_pt(size_t index, size_t dim) const {
    return (*points_)(static_cast<Eigen::Index>(index), static_cast<Eigen::Index>(dim));
  }
  template <class BoundingBox>
  bool kdtree_get_bbox(BoundingBox& /*bbox*/) const {
    return false;
  }

 private:
  const Eigen::MatrixXd* points_;
};

using KnnTree =
    nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<double, PointCloud>,
                                        PointCloud, -1, int>;

class KnnLearner : public Learner {
 public:
  explicit KnnLearner(const LearnerOptions& options) : options_(options) {}
  std::string name() const override { return "LfD-kNN"; }

  bool Fit(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
           const std::vector<int>& /*groups*/, std::string* error) override {
    tree_.reset();
    if (!CheckTrainingData(inputs, outputs, error)) return false;
    if (options_.knn_max_k < 1) return Fail(error, "knn_max_k must be >= 1");
    inputs_ = inputs;
    outputs_ = outputs;
    cloud_ = std::make_unique<PointCloud>(&inputs_);
    tree_ = std::make_unique<KnnTree>(static_cast<int>(inputs_.cols()), *cloud_,
                                      nanoflann::KDTreeSingleIndexAdaptorParams(10));
    tree_->buildIndex();
    const int n = static_cast<int>(inputs_.rows());
    const int max_k = std::max(1, std::min(options_.knn_max_k, n - 1));
    if (n == 1) {
      k_ = 1;
      return true;
    }
    // Leave-one-out: the max_k + 1 nearest include the sample itself, which is dropped. Prefix sums
    // give every k's prediction from one query.
    Eigen::VectorXd squared_error = Eigen::VectorXd::Zero(max_k);
    std::vector<int> index(max_k + 1);
    std::vector<double> distance(max_k + 1);
    std::vector<double> query(inputs_.cols());
    for (int i = 0; i < n; ++i) {
      for (Eigen::Index c = 0; c < inputs_.cols(); ++c) query[c] = inputs_(i, c);
      const size_t found = tree_->knnSearch(query.data(), max_k + 1, index.data(), distance.data());
      std::vector<int> neighbours;
      neighbours.reserve(max_k);
      for (size_t j = 0; j < found && static_cast<int>(neighbours.size()) < max_k; ++j) {
        if (index[j] != i) neighbours.push_back(index[j]);
      }
      Eigen::RowVectorXd sum = Eigen::RowVectorXd::Zero(outputs_.cols());
      for (int k = 1; k <= max_k; ++k) {
        sum += outputs_.row(neighbours[std::min<size_t>(k, neighbours.size()) - 1]);
        squared_error[k - 1] += (outputs_.row(i) - sum / k).squaredNorm();
      }
    }
    k_ = 1;
    for (int k = 2; k <= max_k; ++k) {
      // Ties (to rounding) go to the smaller k.
      if (squared_error[k - 1] < squared_error[k_ - 1] * (1.0 - 1e-12)) k_ = k;
    }
    cv_error_ = squared_error / n;
    return true;
  }

  bool Predict(const Eigen::MatrixXd& test_inputs, Eigen::MatrixXd* mean,
               std::string* error) const override {
    if (!tree_) return Fail(error, "the model is not fitted (call Fit first)");
    if (!CheckTestInputs(test_inputs, static_cast<int>(inputs_.cols()), error)) return false;
    const int k = std::min<int>(k_, static_cast<int>(inputs_.rows()));
    mean->resize(test_inputs.rows(), outputs_.cols());
    std::vector<int> index(k);
    std::vector<double> distance(k);
    std::vector<double> query(test_inputs.cols());
    for (Eigen::Index t = 0; t < test_inputs.rows(); ++t) {
      for (Eigen::Index c = 0; c < test_inputs.cols(); ++c) query[c] = test_inputs(t, c);
      const size_t found = tree_->knnSearch(query.data(), k, index.data(), distance.data());
      Eigen::RowVectorXd sum = Eigen::RowVectorXd::Zero(outputs_.cols());
      for (size_t j = 0; j < found; ++j) sum += outputs_.row(index[j]);
      mean->row(t) = sum / static_cast<double>(found);
    }
    return true;
  }

  Eigen::VectorXd leverage() const override { return Eigen::VectorXd::Ones(outputs_.rows()); }

 private:
  LearnerOptions options_;
  Eigen::MatrixXd inputs_;
  Eigen::MatrixXd outputs_;
  std::unique_ptr<PointCloud> cloud_;
  std::unique_ptr<KnnTree> tree_;
  int k_ = 1;
  Eigen::VectorXd cv_error_;
};

}  // namespace

std::unique_ptr<Learner> MakeKnnLearner(const LearnerOptions& options) {
  return std::make_unique<KnnLearner>(options);
}

}  // namespace internal
}  // namespace levgp
