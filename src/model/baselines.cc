// The experiments' baselines that are not leverage methods: k nearest neighbours, the Student-t GP
// with the Laplace approximation, iterative trimming and relevance pursuit (docs/baselines.md).
#include "model/baselines.h"

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <limits>
#include <nanoflann.hpp>
#include <numeric>
#include <vector>

#include "levgp/kernels/kernel_matrix.h"
#include "levgp/linalg/dense_cholesky.h"
#include "levgp/optim/hyperparameter_fit.h"
#include "levgp/optim/robust_fit.h"
#include "optim/subsample.h"

namespace levgp {
namespace internal {
namespace {

constexpr double kLogTwoPi = 1.8378770664093453;

bool Fail(std::string* error, const std::string& what) {
  if (error) *error = what;
  return false;
}

bool CheckTestInputs(const Eigen::MatrixXd& test_inputs, int dim, std::string* error) {
  if (test_inputs.cols() != dim) {
    return Fail(error, "test inputs have " + std::to_string(test_inputs.cols()) +
                           " columns, the model " + std::to_string(dim));
  }
  if (!test_inputs.allFinite()) return Fail(error, "test inputs contain a non-finite value");
  return true;
}

Eigen::MatrixXd SelectRows(const Eigen::MatrixXd& m, const std::vector<int>& rows) {
  Eigen::MatrixXd out(static_cast<Eigen::Index>(rows.size()), m.cols());
  for (size_t r = 0; r < rows.size(); ++r) out.row(static_cast<Eigen::Index>(r)) = m.row(rows[r]);
  return out;
}

// k_psd between test and training inputs (n* x n), the noise excluded.
Eigen::MatrixXd CrossCovariance(const Kernel& kernel, const Eigen::MatrixXd& test,
                                const Eigen::MatrixXd& train) {
  const int d = static_cast<int>(train.cols());
  const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> a = test;
  const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> b = train;
  Eigen::MatrixXd cross(test.rows(), train.rows());
  for (Eigen::Index j = 0; j < train.rows(); ++j)
    for (Eigen::Index i = 0; i < test.rows(); ++i)
      cross(i, j) = kernel.Evaluate(a.row(i).data(), b.row(j).data(), d);
  return cross;
}

// k_psd on the training inputs (n x n, noise excluded).
Eigen::MatrixXd BaseMatrix(const Kernel& kernel, const Eigen::MatrixXd& inputs, int threads) {
  KernelMatrix matrix(inputs, KernelMatrix::Storage::kDense, threads);
  matrix.SetKernel(kernel);
  return matrix.dense_base();
}

// DenseCholesky of K, retrying with a growing diagonal jitter (as FactorizeWithJitter does).
bool FactorizeDenseWithJitter(const Eigen::MatrixXd& K, DenseCholesky* cholesky,
                              std::string* error) {
  if (cholesky->FactorizeDense(K, error)) return true;
  const double scale = K.diagonal().mean();
  for (double share = 1e-10; share <= 1e-4 * 1.0001; share *= 10.0) {
    Eigen::MatrixXd jittered = K;
    jittered.diagonal().array() += share * scale;
    if (cholesky->FactorizeDense(jittered, error)) return true;
  }
  return false;
}

// ---------------------------------------------------------------------------------------------
// LfD-kNN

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

// ---------------------------------------------------------------------------------------------
// LfD-RGP: Student-t likelihood, Laplace approximation.

struct LaplaceMode {
  Eigen::VectorXd a;  // K^-1 f at the mode = grad log p(y | f) there.
  Eigen::VectorXd f;
  double psi = -std::numeric_limits<double>::infinity();
  double log_marginal_likelihood = -std::numeric_limits<double>::infinity();
};

double Psi(const Eigen::VectorXd& y, const Eigen::VectorXd& f, const Eigen::VectorXd& a, double dof,
           double scale2) {
  // sum_i log t(y_i - f_i) with the normaliser taken out of the loop (lgamma is slow).
  const double normaliser = StudentTLogDensity(0.0, dof, scale2);
  const double log_kernel =
      (-0.5 * (dof + 1.0)) * ((y - f).array().square() / (dof * scale2)).log1p().sum();
  return normaliser * static_cast<double>(y.size()) + log_kernel - 0.5 * a.dot(f);
}

// Mode of Psi(f) = log p(y|f) - 1/2 f^T K^-1 f from the start a0 (f0 = K a0), with f = K a. Newton
// with the curvature W clipped at a small positive floor (W < 0 where r^2 > dof scale2), so
// K^-1 + W_clipped is positive definite and the step is an ascent direction; step halving on Psi
// makes every accepted step increase it. The linear algebra is R&W Alg. 3.1 with B = I + sW K sW.
LaplaceMode FindMode(const Eigen::MatrixXd& K, const Eigen::VectorXd& y, double dof, double scale2,
                     const Eigen::VectorXd& a0) {
  const double curvature_floor = 1e-8 * (dof + 1.0) / (dof * scale2);
  LaplaceMode mode;
  mode.a = a0;
  mode.f = K * a0;
  mode.psi = Psi(y, mode.f, mode.a, dof, scale2);
  for (int iteration = 0; iteration < 50; ++iteration) {
    const Eigen::ArrayXd r = (y - mode.f).array();
    const Eigen::ArrayXd denominator = dof * scale2 + r.square();
    const Eigen::ArrayXd gradient = (dof + 1.0) * r / denominator;
    const Eigen::ArrayXd w =
        ((dof + 1.0) * (dof * scale2 - r.square()) / denominator.square()).max(curvature_floor);
    const Eigen::ArrayXd sw = w.sqrt();
    Eigen::MatrixXd B = (sw.matrix() * sw.matrix().transpose()).cwiseProduct(K);
    B.diagonal().array() += 1.0;
    const Eigen::LLT<Eigen::MatrixXd> llt(B);
    if (llt.info() != Eigen::Success) break;
    const Eigen::VectorXd b = (w * mode.f.array() + gradient).matrix();
    const Eigen::VectorXd newton_a =
        b - (sw * llt.solve((sw * (K * b).array()).matrix()).array()).matrix();
    bool accepted = false;
    double step = 1.0;
    for (int halving = 0; halving < 30; ++halving, step *= 0.5) {
      const Eigen::VectorXd trial_a = mode.a + step * (newton_a - mode.a);
      const Eigen::VectorXd trial_f = K * trial_a;
      const double trial_psi = Psi(y, trial_f, trial_a, dof, scale2);
      if (std::isfinite(trial_psi) && trial_psi >= mode.psi) {
        const double gain = trial_psi - mode.psi;
        mode.a = trial_a;
        mode.f = trial_f;
        mode.psi = trial_psi;
        accepted = gain > 1e-9 * (1.0 + std::abs(trial_psi));
        break;
      }
    }
    if (!accepted) break;
  }
  return mode;
}

// Laplace: log q(y) = Psi(f_hat) - 1/2 log|I + K W| with the true (possibly negative) W. At a
// local maximum K^-1 + W is positive definite, so the determinant is positive; a non-positive one
// means the search stopped short of a maximum and the point is discarded.
void LaplaceLogMarginal(const Eigen::MatrixXd& K, const Eigen::VectorXd& y, double dof,
                        double scale2, LaplaceMode* mode) {
  const Eigen::Index n = y.size();
  const Eigen::ArrayXd r = (y - mode->f).array();
  const Eigen::ArrayXd denominator = dof * scale2 + r.square();
  const Eigen::ArrayXd w = (dof + 1.0) * (dof * scale2 - r.square()) / denominator.square();
  Eigen::MatrixXd A = K * w.matrix().asDiagonal();
  A.diagonal().array() += 1.0;
  const Eigen::PartialPivLU<Eigen::MatrixXd> lu(A);
  const Eigen::MatrixXd& U = lu.matrixLU();
  double log_abs_det = 0.0;
  double sign = lu.permutationP().determinant();
  for (Eigen::Index i = 0; i < n; ++i) {
    log_abs_det += std::log(std::abs(U(i, i)));
    if (U(i, i) < 0.0) sign = -sign;
  }
  if (sign > 0.0 && std::isfinite(log_abs_det))
    mode->log_marginal_likelihood = mode->psi - 0.5 * log_abs_det;
}

// The opening the dense robust baselines share: checked data, at most kMaxDenseBaselineSamples
// samples, and the kernel and output offset of the plain GP on all of the data.
bool StartFromPlainGp(const std::string& name, const Eigen::MatrixXd& inputs,
                      const Eigen::MatrixXd& outputs, const LearnerOptions& options, Kernel* kernel,
                      Eigen::RowVectorXd* offset, std::string* error) {
  if (!CheckTrainingData(inputs, outputs, error)) return false;
  if (inputs.rows() > kMaxDenseBaselineSamples) {
    return Fail(error, name + " is dense-only and accepts at most " +
                           std::to_string(kMaxDenseBaselineSamples) + " samples, got " +
                           std::to_string(inputs.rows()));
  }
  PlainGp plain;
  if (!plain.Fit(inputs, outputs, options, nullptr, error)) return false;
  *kernel = plain.kernel();
  *offset = plain.offset();
  return true;
}

class StudentTLearner : public Learner {
 public:
  explicit StudentTLearner(const LearnerOptions& options)
      : options_(options), kernel_(options.hyperparameters) {}
  std::string name() const override { return "LfD-RGP"; }

  bool Fit(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
           const std::vector<int>& /*groups*/, std::string* error) override {
    fitted_ = false;
    if (!(options_.student_t_dof > 0.0)) return Fail(error, "student_t_dof must be positive");
    // Kernel of the plain GP; the Student-t scale is then chosen on its own.
    if (!StartFromPlainGp("LfD-RGP", inputs, outputs, options_, &kernel_, &offset_, error))
      return false;
    const int n = static_cast<int>(inputs.rows());
    inputs_ = inputs;
    const Eigen::MatrixXd centred = outputs.rowwise() - offset_;
    const Eigen::MatrixXd K = BaseMatrix(kernel_, inputs, options_.threads);
    const double dof = options_.student_t_dof;
    const double noise = kernel_.noise_variance();

    DenseCholesky cholesky;
    Eigen::MatrixXd noisy = K;
    noisy.diagonal().array() += noise;
    if (!FactorizeDenseWithJitter(noisy, &cholesky, error)) return false;
    const Eigen::MatrixXd gp_alpha = cholesky.Solve(centred);

    // Scales from large (nearly Gaussian, one mode) to small; each scale starts from the plain GP
    // posterior mean and from the previous scale's mode (f = 0 for the first), the higher Psi wins.
    std::vector<double> grid;
    if (options_.fit_hyperparameters) {
      for (int k = 1; k >= -8; --k) grid.push_back(noise * std::pow(2.0, k));
    } else {
      grid.push_back(noise);
    }
    double best = -std::numeric_limits<double>::infinity();
    Eigen::MatrixXd previous_a = Eigen::MatrixXd::Zero(n, centred.cols());
    for (double scale2 : grid) {
      double total = 0.0;
      Eigen::MatrixXd a(n, centred.cols());
      Eigen::MatrixXd residual(n, centred.cols());
      for (Eigen::Index o = 0; o < centred.cols(); ++o) {
        const Eigen::VectorXd y = centred.col(o);
        LaplaceMode mode = FindMode(K, y, dof, scale2, previous_a.col(o));
        const LaplaceMode other = FindMode(K, y, dof, scale2, gp_alpha.col(o));
        if (other.psi > mode.psi) mode = other;
        LaplaceLogMarginal(K, y, dof, scale2, &mode);
        total += mode.log_marginal_likelihood;
        a.col(o) = mode.a;
        residual.col(o) = y - mode.f;
      }
      previous_a = a;
      if (std::isfinite(total) && total > best) {
        best = total;
        scale2_ = scale2;
        a_ = a;
        // Posterior precision weight of the scale mixture, normalised to (0, 1].
        weight_ = (dof / (dof + residual.array().square() / scale2)).rowwise().mean();
      }
    }
    if (!std::isfinite(best)) {
      return Fail(error, "LfD-RGP: the Laplace approximation found no maximum for any scale");
    }
    log_marginal_likelihood_ = best;
    fitted_ = true;
    return true;
  }

  bool Predict(const Eigen::MatrixXd& test_inputs, Eigen::MatrixXd* mean,
               std::string* error) const override {
    if (!fitted_) return Fail(error, "the model is not fitted (call Fit first)");
    if (!CheckTestInputs(test_inputs, static_cast<int>(inputs_.cols()), error)) return false;
    // Laplace predictive mean k*^T grad log p(y | f_hat) = k*^T K^-1 f_hat (R&W Eq. 3.21).
    *mean = (CrossCovariance(kernel_, test_inputs, inputs_) * a_).rowwise() + offset_;
    return true;
  }

  Eigen::VectorXd leverage() const override { return weight_; }

 private:
  LearnerOptions options_;
  Kernel kernel_;
  bool fitted_ = false;
  Eigen::MatrixXd inputs_;
  Eigen::RowVectorXd offset_;
  Eigen::MatrixXd a_;
  Eigen::VectorXd weight_;
  double scale2_ = 0.0;
  double log_marginal_likelihood_ = 0.0;
};

// ---------------------------------------------------------------------------------------------
// LfD-Trim

class TrimmingLearner : public Learner {
 public:
  explicit TrimmingLearner(const LearnerOptions& options) : options_(options) {}
  std::string name() const override { return "LfD-Trim"; }

  bool Fit(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
           const std::vector<int>& /*groups*/, std::string* error) override {
    gp_ = PlainGp();
    if (!CheckTrainingData(inputs, outputs, error)) return false;
    const int n = static_cast<int>(inputs.rows());
    constexpr double kThreshold = 3.0;
    constexpr int kMaxRounds = 20;
    const int min_kept = (n + 1) / 2;
    std::vector<bool> kept(n, true);
    rounds_ = 0;
    for (int round = 0; round < kMaxRounds; ++round) {
      std::vector<int> inside, outside;
      for (int i = 0; i < n; ++i) (kept[i] ? inside : outside).push_back(i);
      PlainGp gp;
      const Kernel previous = gp_.is_fitted() ? gp_.kernel() : options_.hyperparameters;
      if (!gp.Fit(SelectRows(inputs, inside), SelectRows(outputs, inside), options_,
                  gp_.is_fitted() ? &previous : nullptr, error))
        return false;
      gp_ = std::move(gp);
      kept_ = kept;
      rounds_ = round + 1;
      // Standardised residuals: leave-one-out for the kept samples, the ordinary noisy predictive
      // for the removed ones. One score per sample: the root mean square over outputs.
      Eigen::VectorXd score(n);
      Eigen::MatrixXd loo;
      if (!gp_.LeaveOneOut(&loo, error)) return false;
      for (size_t r = 0; r < inside.size(); ++r)
        score[inside[r]] =
            std::sqrt(loo.row(static_cast<Eigen::Index>(r)).squaredNorm() / loo.cols());
      if (!outside.empty()) {
        Eigen::MatrixXd mean, variance;
        if (!gp_.Predict(SelectRows(inputs, outside), &mean, &variance, error)) return false;
        for (size_t r = 0; r < outside.size(); ++r) {
          const auto row = static_cast<Eigen::Index>(r);
          score[outside[r]] =
              std::sqrt(((outputs.row(outside[r]) - mean.row(row)).array().square() /
                         variance.row(row).array())
                            .sum() /
                        static_cast<double>(outputs.cols()));
        }
      }
      std::vector<bool> next(n);
      int count = 0;
      for (int i = 0; i < n; ++i) count += (next[i] = score[i] <= kThreshold);
      if (count < min_kept) {
        // Never drop more than half: keep the min_kept best-explained samples.
        std::vector<int> order(n);
        std::iota(order.begin(), order.end(), 0);
        std::stable_sort(order.begin(), order.end(),
                         [&score](int a, int b) { return score[a] < score[b]; });
        std::fill(next.begin(), next.end(), false);
        for (int r = 0; r < min_kept; ++r) next[order[r]] = true;
      }
      if (next == kept) break;
      kept = next;
    }
    return true;
  }

  bool Predict(const Eigen::MatrixXd& test_inputs, Eigen::MatrixXd* mean,
               std::string* error) const override {
    if (!gp_.is_fitted()) return Fail(error, "the model is not fitted (call Fit first)");
    return gp_.Predict(test_inputs, mean, nullptr, error);
  }

  Eigen::VectorXd leverage() const override {
    Eigen::VectorXd g(static_cast<Eigen::Index>(kept_.size()));
    for (size_t i = 0; i < kept_.size(); ++i)
      g[static_cast<Eigen::Index>(i)] = kept_[i] ? 1.0 : 0.0;
    return g;
  }

 private:
  LearnerOptions options_;
  PlainGp gp_;
  std::vector<bool> kept_;
  int rounds_ = 0;
};

// ---------------------------------------------------------------------------------------------
// RRP: relevance pursuit (Ament et al. 2024).

// K^-1, alpha = K^-1 Y and log|K| of K = K0 + diag(rho), kept current by Sherman-Morrison updates.
class NoiseState {
 public:
  bool Reset(const Eigen::MatrixXd& K0, const Eigen::MatrixXd& Y, const Eigen::VectorXd& rho,
             std::string* error) {
    Eigen::MatrixXd K = K0;
    K.diagonal() += rho;
    DenseCholesky cholesky;
    if (!FactorizeDenseWithJitter(K, &cholesky, error)) return false;
    inverse_ = cholesky.Inverse();
    alpha_ = cholesky.Solve(Y);
    log_det_ = cholesky.LogDeterminant();
    rho_ = rho;
    Y_ = &Y;
    return true;
  }
  // rho_j <- value: K changes by delta e_j e_j^T.
  void Set(int j, double value) {
    const double delta = value - rho_[j];
    if (delta == 0.0) return;
    const double denominator = 1.0 + delta * inverse_(j, j);
    const double c = delta / denominator;
    const Eigen::VectorXd u = inverse_.col(j);
    const Eigen::RowVectorXd alpha_j = alpha_.row(j);
    inverse_.noalias() -= c * u * u.transpose();
    alpha_.noalias() -= c * u * alpha_j;
    log_det_ += std::log(denominator);
    rho_[j] = value;
  }
  double LogMarginalLikelihood() const {
    const double n = static_cast<double>(alpha_.rows()), m = static_cast<double>(alpha_.cols());
    return -0.5 * Y_->cwiseProduct(alpha_).sum() - 0.5 * m * log_det_ - 0.5 * n * m * kLogTwoPi;
  }
  ExtraNoiseOptimum Optimum(int j) const { return OptimalExtraNoise(inverse_, alpha_, j, rho_[j]); }
  const Eigen::VectorXd& rho() const { return rho_; }
  const Eigen::MatrixXd& alpha() const { return alpha_; }

 private:
  Eigen::MatrixXd inverse_;
  Eigen::MatrixXd alpha_;
  double log_det_ = 0.0;
  Eigen::VectorXd rho_;
  const Eigen::MatrixXd* Y_ = nullptr;
};

// Coordinate-wise closed-form re-optimisation of rho on the support, a few sweeps.
void Sweep(const std::vector<int>& support, int max_sweeps, NoiseState* state) {
  for (int sweep = 0; sweep < max_sweeps; ++sweep) {
    bool changed = false;
    for (int j : support) {
      const ExtraNoiseOptimum best = state->Optimum(j);
      const double old = state->rho()[j];
      if (std::abs(best.rho - old) > 1e-6 * (best.rho + old) + 1e-300) {
        state->Set(j, best.rho);
        changed = true;
      }
    }
    if (!changed) break;
  }
}

class RelevancePursuitLearner : public Learner {
 public:
  explicit RelevancePursuitLearner(const LearnerOptions& options)
      : options_(options), kernel_(options.hyperparameters) {}
  std::string name() const override { return "RRP"; }

  bool Fit(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
           const std::vector<int>& /*groups*/, std::string* error) override {
    fitted_ = false;
    if (!StartFromPlainGp("RRP", inputs, outputs, options_, &kernel_, &offset_, error))
      return false;
    const int n = static_cast<int>(inputs.rows());
    inputs_ = inputs;
    centred_ = outputs.rowwise() - offset_;
    Eigen::MatrixXd K0 = KernelWithNoise();
    Eigen::VectorXd rho;
    if (!SelectSupport(K0, &rho, error)) return false;
    // Hyperparameters: refitted on the complement of S (the rho -> infinity limit of "rho fixed":
    // the library's HyperparameterFit has no per-sample noise), then S is selected again at the new
    // kernel, until S repeats (at most kMaxRounds refits). One refit alone is not enough with many
    // outliers: the plain-GP start absorbs them into a large noise and hides most of them.
    constexpr int kMaxRounds = 3;
    for (int round = 0; options_.fit_hyperparameters && round < kMaxRounds; ++round) {
      std::vector<int> inliers;
      for (int i = 0; i < n; ++i)
        if (rho[i] == 0.0) inliers.push_back(i);
      if (static_cast<int>(inliers.size()) == n) break;
      Kernel refit = kernel_;
      MarginalLikelihood likelihood(SelectRows(inputs, inliers), SelectRows(centred_, inliers),
                                    kernel_, Modulation::kSmooth,
                                    LearnerLikelihoodOptions(options_));
      HyperparameterFit::Summary summary;
      if (!HyperparameterFit().Fit(&likelihood, Eigen::VectorXd::Ones(inliers.size()), &refit,
                                   &summary))
        return Fail(error, "RRP hyperparameter refit: " + summary.message);
      kernel_ = refit;
      K0 = KernelWithNoise();
      Eigen::VectorXd next;
      if (!SelectSupport(K0, &next, error)) return false;
      const bool same = ((next.array() > 0.0) == (rho.array() > 0.0)).all();
      rho = next;
      if (same) break;
    }
    NoiseState state;
    if (!state.Reset(K0, centred_, rho, error)) return false;
    rho_ = rho;
    alpha_ = state.alpha();
    log_marginal_likelihood_ = state.LogMarginalLikelihood();
    fitted_ = true;
    return true;
  }

  bool Predict(const Eigen::MatrixXd& test_inputs, Eigen::MatrixXd* mean,
               std::string* error) const override {
    if (!fitted_) return Fail(error, "the model is not fitted (call Fit first)");
    if (!CheckTestInputs(test_inputs, static_cast<int>(inputs_.cols()), error)) return false;
    *mean = (CrossCovariance(kernel_, test_inputs, inputs_) * alpha_).rowwise() + offset_;
    return true;
  }

  Eigen::VectorXd leverage() const override {
    return (rho_.array() > 0.0)
        .select(Eigen::VectorXd::Zero(rho_.size()), Eigen::VectorXd::Ones(rho_.size()));
  }

 private:
  Eigen::MatrixXd KernelWithNoise() const {
    Eigen::MatrixXd K0 = BaseMatrix(kernel_, inputs_, options_.threads);
    K0.diagonal().array() += kernel_.noise_variance();
    return K0;
  }

  // Forward greedy path at the kernel K0 (noise included): add the sample with the largest exact
  // gain of its optimal rho, re-optimise rho on S by closed-form coordinate sweeps, and record the
  // penalised likelihood L(S) - |S| 1/2 log(n m) (BIC: one extra parameter per sample in S). The
  // path stops kPatience steps after its best point or at |S| = n/2; *rho gets its best point.
  bool SelectSupport(const Eigen::MatrixXd& K0, Eigen::VectorXd* rho, std::string* error) const {
    const int n = static_cast<int>(K0.rows());
    const double penalty = 0.5 * std::log(static_cast<double>(n) * centred_.cols());
    const int cap = n / 2;
    NoiseState state;
    if (!state.Reset(K0, centred_, Eigen::VectorXd::Zero(n), error)) return false;
    std::vector<int> support;
    std::vector<bool> in_support(n, false);
    double best_objective = state.LogMarginalLikelihood();
    *rho = state.rho();
    int since_best = 0;
    constexpr int kPatience = 5;
    while (static_cast<int>(support.size()) < cap && since_best < kPatience) {
      int chosen = -1;
      ExtraNoiseOptimum chosen_optimum;
      for (int i = 0; i < n; ++i) {
        if (in_support[i]) continue;
        const ExtraNoiseOptimum optimum = state.Optimum(i);
        if (optimum.gain > chosen_optimum.gain) {
          chosen = i;
          chosen_optimum = optimum;
        }
      }
      if (chosen < 0) break;  // No sample gains from extra noise.
      state.Set(chosen, chosen_optimum.rho);
      support.push_back(chosen);
      in_support[chosen] = true;
      Sweep(support, 5, &state);
      // Refresh against drift of the rank-one updates.
      if (support.size() % 25 == 0 && !state.Reset(K0, centred_, state.rho(), error)) return false;
      const double objective =
          state.LogMarginalLikelihood() - penalty * static_cast<double>(support.size());
      if (objective > best_objective) {
        best_objective = objective;
        *rho = state.rho();
        since_best = 0;
      } else {
        ++since_best;
      }
    }
    return true;
  }

  LearnerOptions options_;
  Kernel kernel_;
  bool fitted_ = false;
  Eigen::MatrixXd inputs_;
  Eigen::MatrixXd centred_;
  Eigen::RowVectorXd offset_;
  Eigen::VectorXd rho_;
  Eigen::MatrixXd alpha_;
  double log_marginal_likelihood_ = 0.0;
};

}  // namespace

Eigen::RowVectorXd MedianOffset(const Eigen::MatrixXd& outputs) {
  Eigen::RowVectorXd offset = Eigen::RowVectorXd::Zero(outputs.cols());
  if (outputs.rows() == 0) return offset;
  for (Eigen::Index o = 0; o < outputs.cols(); ++o) {
    std::vector<double> column(outputs.col(o).data(), outputs.col(o).data() + outputs.rows());
    std::nth_element(column.begin(), column.begin() + column.size() / 2, column.end());
    offset[o] = column[column.size() / 2];
  }
  return offset;
}

bool CheckTrainingData(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
                       std::string* error) {
  if (inputs.rows() == 0) return Fail(error, "no training samples");
  if (inputs.cols() == 0) return Fail(error, "no input columns");
  if (outputs.cols() == 0) return Fail(error, "no output columns");
  if (inputs.rows() != outputs.rows()) {
    return Fail(error, std::to_string(inputs.rows()) + " input rows but " +
                           std::to_string(outputs.rows()) + " output rows");
  }
  if (!inputs.allFinite()) return Fail(error, "inputs contain a non-finite value");
  if (!outputs.allFinite()) return Fail(error, "outputs contain a non-finite value");
  return true;
}

bool PlainGp::Fit(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
                  const LearnerOptions& options, const Kernel* warm_start, std::string* error) {
  gp_.reset();
  likelihood_.reset();
  if (!CheckTrainingData(inputs, outputs, error)) return false;
  offset_ = MedianOffset(outputs);
  Eigen::MatrixXd centred = outputs.rowwise() - offset_;
  // Each output its own scale, as LeveragedGP's default; the model below is given them scaled.
  scale_ = OutputScales(centred, OutputScale::kRobust);
  centred.array().rowwise() /= scale_.array();
  const int n = static_cast<int>(inputs.rows());
  const LikelihoodOptions likelihood_options = LearnerLikelihoodOptions(options);
  Kernel kernel = options.hyperparameters;
  if (options.fit_hyperparameters)
    kernel = warm_start ? *warm_start : LearnerStartKernel(options, inputs, centred);
  if (!kernel.IsValid(static_cast<int>(inputs.cols()), error)) return false;
  likelihood_ = std::make_unique<MarginalLikelihood>(inputs, centred, kernel, Modulation::kSmooth,
                                                     likelihood_options);
  if (options.fit_hyperparameters) {
    HyperparameterFit::Summary summary;
    // The full-scale model has no hyperparameter gradient: its hyperparameters come from the exact
    // GP on the leverage methods' seeded subsample (RobustFit). Dense and sparse plain GPs keep
    // their fit on all samples (the published LfD-GP figures up to 5,000 samples).
    const int subsample = RobustFit::Options().hyperparameter_subsample;
    const bool ok =
        likelihood_->is_full_scale() && n > subsample
            ? FitHyperparametersOnRows(likelihood_.get(), likelihood_options,
                                       HyperparameterSubsample(n, subsample, options.seed),
                                       Eigen::VectorXd::Ones(n), HyperparameterFit::Options(),
                                       &kernel, &summary)
            : HyperparameterFit().Fit(likelihood_.get(), Eigen::VectorXd::Ones(n), &kernel,
                                      &summary);
    if (!ok) {
      likelihood_.reset();
      return Fail(error, "hyperparameter fit: " + summary.message);
    }
  }
  LeveragedGP::Options gp_options;
  // Centred and scaled here, so that the likelihood above sees the same Y.
  gp_options.center_outputs = false;
  gp_options.output_scale = OutputScale::kShared;
  gp_options.likelihood = likelihood_options;
  gp_options.seed = options.seed;
  auto gp = std::make_unique<LeveragedGP>(kernel, gp_options);
  if (!gp->Condition(inputs, centred, Eigen::VectorXd::Ones(n), error)) {
    likelihood_.reset();
    return false;
  }
  gp_ = std::move(gp);
  return true;
}

bool PlainGp::Predict(const Eigen::MatrixXd& test_inputs, Eigen::MatrixXd* mean,
                      Eigen::MatrixXd* noisy_variance, std::string* error) const {
  if (!gp_) return Fail(error, "the model is not fitted (call Fit first)");
  Prediction prediction;
  if (noisy_variance ? !gp_->Predict(test_inputs, &prediction, error)
                     : !gp_->PredictMean(test_inputs, &prediction.mean, error))
    return false;
  *mean = (prediction.mean.array().rowwise() * scale_.array()).matrix().rowwise() + offset_;
  if (noisy_variance)
    *noisy_variance =
        (prediction.noisy_variance.array().rowwise() * scale_.array().square()).matrix();
  return true;
}

bool PlainGp::LeaveOneOut(Eigen::MatrixXd* standardized, std::string* error) {
  if (!likelihood_) return Fail(error, "the model is not fitted (call Fit first)");
  return LeaveOneOutResiduals(likelihood_.get(), Eigen::VectorXd::Ones(likelihood_->num_samples()),
                              standardized, error);
}

ExtraNoiseOptimum OptimalExtraNoise(const Eigen::MatrixXd& kernel_inverse,
                                    const Eigen::MatrixXd& alpha, int sample, double current_rho) {
  const double precision = kernel_inverse(sample, sample);
  const double m = static_cast<double>(alpha.cols());
  // Mean over outputs of the squared leave-one-out residual, and the LOO variance without rho_i.
  const double residual2 = alpha.row(sample).squaredNorm() / (precision * precision) / m;
  const double variance = std::max(1.0 / precision - current_rho, 1e-300);
  ExtraNoiseOptimum optimum;
  optimum.rho = std::max(0.0, residual2 - variance);
  // m * [-1/2 residual2 / s - 1/2 log s] at s = variance + rho, new minus current.
  auto term = [&](double rho) {
    const double s = variance + rho;
    return -0.5 * m * (residual2 / s + std::log(s));
  };
  optimum.gain = term(optimum.rho) - term(current_rho);
  return optimum;
}

double StudentTLogDensity(double residual, double dof, double scale2) {
  return std::lgamma(0.5 * (dof + 1.0)) - std::lgamma(0.5 * dof) -
         0.5 * std::log(dof * M_PI * scale2) -
         0.5 * (dof + 1.0) * std::log1p(residual * residual / (dof * scale2));
}

std::unique_ptr<Learner> MakeKnnLearner(const LearnerOptions& options) {
  return std::make_unique<KnnLearner>(options);
}
std::unique_ptr<Learner> MakeStudentTLearner(const LearnerOptions& options) {
  return std::make_unique<StudentTLearner>(options);
}
std::unique_ptr<Learner> MakeTrimmingLearner(const LearnerOptions& options) {
  return std::make_unique<TrimmingLearner>(options);
}
std::unique_ptr<Learner> MakeRelevancePursuitLearner(const LearnerOptions& options) {
  return std::make_unique<RelevancePursuitLearner>(options);
}

LikelihoodOptions LearnerLikelihoodOptions(const LearnerOptions& options) {
  LikelihoodOptions likelihood;
  likelihood.threads = options.threads;
  likelihood.seed = options.seed;
  likelihood.full_scale = options.full_scale;
  likelihood.should_stop = options.should_stop;
  return likelihood;
}

Kernel LearnerStartKernel(const LearnerOptions& options, const Eigen::MatrixXd& inputs,
                          const Eigen::MatrixXd& outputs) {
  Kernel kernel = InitialKernel(options.kernel, inputs, outputs);
  if (options.ard) kernel.set_input_scales(std::vector<double>(inputs.cols(), 1.0));
  return kernel;
}

}  // namespace internal
}  // namespace levgp
