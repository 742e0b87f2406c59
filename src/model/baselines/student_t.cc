// LfD-RGP: the GP with a Student-t likelihood, by the Laplace approximation (docs/baselines.md).
#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <cmath>
#include <limits>
#include <vector>

#include "levgp/linalg/dense_cholesky.h"
#include "model/baselines.h"
#include "model/baselines/common.h"

namespace levgp {
namespace internal {
namespace {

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
    // Laplace predictive mean k*^T grad log p(y | f_hat) = k*^T K^-1 f_hat (R&W Eq. 3.21).
    return KernelMean(fitted_, kernel_, inputs_, a_, offset_, test_inputs, mean, error);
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

}  // namespace

double StudentTLogDensity(double residual, double dof, double scale2) {
  return std::lgamma(0.5 * (dof + 1.0)) - std::lgamma(0.5 * dof) -
         0.5 * std::log(dof * M_PI * scale2) -
         0.5 * (dof + 1.0) * std::log1p(residual * residual / (dof * scale2));
}

std::unique_ptr<Learner> MakeStudentTLearner(const LearnerOptions& options) {
  return std::make_unique<StudentTLearner>(options);
}

}  // namespace internal
}  // namespace levgp
