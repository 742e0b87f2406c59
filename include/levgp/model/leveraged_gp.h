// The leveraged GP as users meet it: fit leverages (and optionally hyperparameters), then predict.
#ifndef LEVGP_MODEL_LEVERAGED_GP_H_
#define LEVGP_MODEL_LEVERAGED_GP_H_

#include "levgp/export.h"

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "levgp/kernels/kernel.h"
#include "levgp/likelihood/marginal_likelihood.h"
#include "levgp/optim/binary_leverage_search.h"
#include "levgp/optim/hyperparameter_fit.h"
#include "levgp/optim/leverage_optimizer.h"

namespace levgp {

/// How PLM is started. g = 1 everywhere is a stationary point of the smooth modulation for every
/// lambda (dM/dg vanishes where all leverages are equal), so every rule breaks that symmetry.
enum class StartRule {
  /// Leave-one-out residuals of the plain GP (all g = 1): g_i = 1 where the standardised residual
  /// |z_i| <= start_threshold, falling as start_threshold / |z_i| beyond. Seeded jitter is added.
  kResidual,
  /// g_i uniform in [1 - start_jitter, 1], seeded: the paper's method with a symmetry break.
  kJitter,
  /// The leverages given to Fit (clipped to [0, 1]), plus seeded jitter.
  kGiven,
};
LEVGP_EXPORT const char* ToString(StartRule rule);
LEVGP_EXPORT bool FromString(const std::string& text, StartRule* rule);

/// How leverages are optimised.
enum class FitMethod {
  /// Binary leverages by exact flip search with a noise continuation (BinaryLeverageSearch): the
  /// default, because on fields with outliers it beats the continuous PLM by a wide margin
  /// (docs/robust_fit.md). l1 objective only.
  kBinary,
  /// The paper's proximal linearized minimisation over [0, 1]^n, with any regulariser.
  kProximal,
};
LEVGP_EXPORT const char* ToString(FitMethod method);
LEVGP_EXPORT bool FromString(const std::string& text, FitMethod* method);

/// The predictive distribution at test inputs (shared leverage 1), Rasmussen & Williams Eq. (2.25).
struct LEVGP_EXPORT Prediction {
  Eigen::MatrixXd mean;          ///< n* x m.
  Eigen::VectorXd variance;      ///< Latent function variance, shared by all outputs (n*).
  Eigen::VectorXd noisy_variance;  ///< variance + noise variance.
};

/// The facade of the library: robust fit of the leverages (the l1 objective of Eqs. 9-10, by the flip
/// search or by PLM, Eq. 11), optionally alternating with the kernel hyperparameters, then
/// prediction with the GP conditioned on the data at those leverages (test leverage 1).
class LEVGP_EXPORT LeveragedGP {
 public:
  struct LEVGP_EXPORT Options {
    Modulation modulation = Modulation::kSmooth;
    FitMethod method = FitMethod::kBinary;
    LikelihoodOptions likelihood;
    /// kProximal: PLM options (regulariser, lambda, tolerances).
    LeverageOptimizer::Options optimizer;
    /// kBinary: flip search options (lambda, noise continuation).
    BinaryLeverageSearch::Options binary;
    /// Subtract each output's median before fitting and add it back in Predict: the GP prior has
    /// zero mean, and the median is not moved by outliers. Off gives the plain zero-mean model.
    bool center_outputs = true;
    StartRule start = StartRule::kResidual;
    double start_threshold = 2.0;
    double start_jitter = 1e-3;
    std::uint64_t seed = 1;
    /// Fit hyperparameters too, alternating with PLM (hyperparameters at fixed leverage, then PLM at
    /// fixed hyperparameters) until the objective stalls or max_alternations.
    bool fit_hyperparameters = false;
    HyperparameterFit::Options hyperparameter_fit;
    /// Above this many samples every hyperparameter fit runs on a seeded random subsample of this
    /// size (its leverages restricted to it), the support radius capped by max_mean_neighbours of
    /// all of the data; the leverages are always fitted on all samples. On all 5,000 samples of a
    /// field one RLfD-bin fit took 568 s, most of it in the alternating hyperparameter fits.
    /// 0: always all samples.
    int hyperparameter_subsample = 2000;
    int max_alternations = 8;
    double alternation_tolerance = 1e-4;
    /// Optional group id per sample: all samples of one group share one leverage.
    std::vector<int> groups;
    /// With fit_hyperparameters: fit the plain GP's hyperparameters (all g = 1) before the first
    /// leverage step. Turn off when resuming from a checkpoint whose kernel is already fitted.
    bool initial_hyperparameter_fit = true;
    /// Cancellation: polled by every optimiser at every iteration (PLM, flip search, LBFGS); when it
    /// returns true Fit stops, returns false and sets Summary::cancelled. Must be cheap, thread-safe
    /// to call from the fitting thread (e.g. read a std::atomic<bool> set by a signal handler) and
    /// must not throw. May be empty.
    std::function<bool()> should_stop;
    /// Called after every accepted leverage iteration (PLM iteration or flip round) and after every
    /// hyperparameter refit, with the per-sample leverages and the current kernel: the state a
    /// resume (StartRule::kGiven, initial_hyperparameter_fit = false) continues from. The CLI's
    /// --checkpoint writes it. Must not throw. May be empty.
    std::function<void(const Eigen::VectorXd& leverage, const Kernel& kernel)> checkpoint;

    bool IsValid(std::string* error) const;
  };

  struct LEVGP_EXPORT Summary {
    bool success = false;
    std::string message = "Fit was not called.";
    std::string solver;  ///< "dense" or "cholmod".
    StartRule start = StartRule::kResidual;
    int alternations = 0;
    double seconds = 0.0;
    double final_objective = 0.0;
    double final_log_marginal_likelihood = 0.0;
    double sparsity = 0.0;
    /// Diagonal jitter added to K for the final factorisation (0 if none): K was not numerically
    /// positive definite, and the model is that of noise variance w2 + jitter. The schedule is
    /// 1e-10, 1e-9, ..., 1e-4 times the mean diagonal of K (docs/reliability.md).
    double jitter = 0.0;
    /// Fit was stopped by Options::should_stop (success is false).
    bool cancelled = false;
    std::vector<LeverageOptimizer::Summary> optimizer;
    std::vector<BinaryLeverageSearch::Summary> binary;
    std::vector<HyperparameterFit::Summary> hyperparameters;
    std::string BriefReport() const;
    std::string FullReport() const;
  };

  explicit LeveragedGP(const Kernel& kernel);
  LeveragedGP(const Kernel& kernel, const Options& options);
  ~LeveragedGP();
  LeveragedGP(LeveragedGP&&) noexcept;
  LeveragedGP& operator=(LeveragedGP&&) noexcept;

  /// Robust fit on inputs (n x d) and outputs (n x m). `initial_leverage` is used by StartRule::kGiven
  /// (empty otherwise). Returns false (with summary->message) on bad input (empty, mismatched or
  /// non-finite data, invalid kernel or options), a problem above the memory limit
  /// (LikelihoodOptions::max_memory_bytes), numerical failure, or cancellation. Never throws:
  /// Fit, Condition and Predict turn any exception (std::bad_alloc) into false and a message.
  bool Fit(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs, Summary* summary,
           const Eigen::VectorXd& initial_leverage = Eigen::VectorXd());

  /// No optimisation: condition on the data with the given leverages (in [-1, 1]; -1 makes a negative
  /// example) and the current kernel.
  bool Condition(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
                 const Eigen::VectorXd& leverage, std::string* error);

  /// Mean and variances at test inputs (test leverage 1). Requires Fit or Condition.
  bool Predict(const Eigen::MatrixXd& test_inputs, Prediction* prediction, std::string* error) const;

  const Kernel& kernel() const { return kernel_; }
  const Options& options() const { return options_; }
  const Eigen::VectorXd& leverage() const { return leverage_; }
  const Eigen::MatrixXd& inputs() const { return inputs_; }
  /// Training outputs as given (not centred).
  const Eigen::MatrixXd& outputs() const { return outputs_; }
  /// Per-output offset subtracted before fitting (zeros unless center_outputs).
  const Eigen::RowVectorXd& output_offset() const { return output_offset_; }
  bool is_conditioned() const { return likelihood_ != nullptr; }

 private:
  bool Prepare(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs, std::string* error);
  bool FitUnguarded(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
                    Summary* summary, const Eigen::VectorXd& initial_leverage);
  bool ConditionUnguarded(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
                          const Eigen::VectorXd& leverage, std::string* error);
  bool PredictUnguarded(const Eigen::MatrixXd& test_inputs, Prediction* prediction,
                        std::string* error) const;
  Eigen::VectorXd StartingLeverage(const Eigen::VectorXd& initial_leverage);
  bool FitProximal(Summary* summary, const Eigen::VectorXd& initial_leverage);
  bool FitBinary(Summary* summary, const Eigen::VectorXd& initial_leverage);
  /// Fits kernel_ at `leverage` with Options::hyperparameter_fit and should_stop (on the subsample
  /// above hyperparameter_subsample) and sets it in likelihood_.
  bool FitHyperparameters(const Eigen::VectorXd& leverage, HyperparameterFit::Summary* summary);

  Kernel kernel_;
  Options options_;
  Eigen::MatrixXd inputs_;
  Eigen::MatrixXd outputs_;
  Eigen::RowVectorXd output_offset_;
  Eigen::VectorXd leverage_;
  std::unique_ptr<MarginalLikelihood> likelihood_;
  std::vector<int> hyper_subsample_;  ///< Samples of the subsampled hyperparameter fits (sorted).
};

/// Leave-one-out standardised residuals of a GP with the given leverages: z_i = alpha_i / sqrt(Kinv_ii)
/// per output (n x m), from one factorisation (Rasmussen & Williams Eq. 5.12).
LEVGP_EXPORT bool LeaveOneOutResiduals(MarginalLikelihood* likelihood,
                                       const Eigen::VectorXd& leverage,
                                       Eigen::MatrixXd* standardized, std::string* error);

}  // namespace levgp

#endif  // LEVGP_MODEL_LEVERAGED_GP_H_
