// The leveraged GP as users meet it: fit leverages (and optionally hyperparameters), then predict.
#ifndef LEVGP_MODEL_LEVERAGED_GP_H_
#define LEVGP_MODEL_LEVERAGED_GP_H_

#include <Eigen/Core>
#include <chrono>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "levgp/export.h"
#include "levgp/kernels/kernel.h"
#include "levgp/likelihood/marginal_likelihood.h"
#include "levgp/likelihood/vecchia_predictor.h"
#include "levgp/linalg/rank_samples.h"
#include "levgp/model/fit_options.h"
#include "levgp/optim/robust_fit.h"
#include "levgp/optim/vecchia_fit.h"

namespace levgp {

/// The predictive distribution at test inputs (shared leverage 1), Rasmussen & Williams Eq. (2.25).
/// Every column is in its output's units (LeveragedGP::output_scale()).
struct LEVGP_EXPORT Prediction {
  Eigen::MatrixXd mean;            ///< n* x m.
  Eigen::MatrixXd variance;        ///< Latent function variance, n* x m.
  Eigen::MatrixXd noisy_variance;  ///< variance + the output's noise variance, n* x m.
};

/// The scales s_j of the columns of `centred` (outputs less their prior mean) over the first
/// column's, by `rule`: ones for one column or kShared.
LEVGP_EXPORT Eigen::RowVectorXd OutputScales(const Eigen::MatrixXd& centred, OutputScale rule);

/// The facade of the library: robust fit of the leverages (the l1 objective of Eqs. 9-10, by the
/// flip search or by PLM, Eq. 11), optionally alternating with the kernel hyperparameters, then
/// prediction with the GP conditioned on the data at those leverages (test leverage 1).
class LEVGP_EXPORT LeveragedGP {
 public:
  /// Grouped by concern, the shared settings at the top (model/fit_options.h).
  using Options = FitOptions;

  /// What RobustFit reports (alternations, the searches' and fits' summaries, cancelled), and the
  /// model's result.
  struct LEVGP_EXPORT Summary : RobustFit::Summary {
    bool success = false;
    /// MarginalLikelihood::solver_name(): dense, cholmod, full-scale, mumps or full-scale-mumps.
    std::string solver;
    StartRule start = StartRule::kResidual;
    double seconds = 0.0;
    double final_log_marginal_likelihood = 0.0;
    double sparsity = 0.0;
    /// Diagonal jitter added to K for the final factorisation (0 if none): K was not numerically
    /// positive definite, and the model is that of noise variance w2 + jitter. The schedule is
    /// 1e-10, 1e-9, ..., 1e-4 times the mean diagonal of K (docs/reliability.md).
    double jitter = 0.0;
    /// The nearest-neighbour fit (LikelihoodOptions::solver kVecchia), when it ran.
    VecchiaFit::Summary vecchia;
    std::string BriefReport() const;
    std::string FullReport() const;
  };

  explicit LeveragedGP(const Kernel& kernel);
  LeveragedGP(const Kernel& kernel, const Options& options);
  ~LeveragedGP();
  LeveragedGP(LeveragedGP&&) noexcept;
  LeveragedGP& operator=(LeveragedGP&&) noexcept;

  /// Robust fit on inputs (n x d) and outputs (n x m). `initial_leverage` is used by
  /// StartRule::kGiven (empty otherwise). `groups`: one id (>= 0) per sample, the samples sharing
  /// an id sharing one leverage (the samples of one demonstration, good or bad as a whole;
  /// RobustFit::Fit), or empty. Returns false (with summary->message) on bad input
  /// (empty, mismatched or non-finite data, invalid kernel or options), a problem above the memory
  /// limit (LikelihoodOptions::max_memory_bytes), numerical failure, or cancellation. Never throws:
  /// Fit, Condition and Predict turn any exception (std::bad_alloc) into false and a message.
  bool Fit(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs, Summary* summary,
           const Eigen::VectorXd& initial_leverage = Eigen::VectorXd(),
           const std::vector<int>& groups = std::vector<int>());

  /// Robust fit on samples that live on the MPI ranks (io/rank_data.h's ReadCsvOnRanks), so that
  /// no process, this one included, holds the data: the likelihood is MarginalLikelihood's
  /// RankSamples one (LikelihoodOptions::solver kMumps, a compact kernel), the outputs are
  /// centred on their exact median found on the ranks. What still needs the samples here is
  /// refused with a message saying so: fitted hyperparameters (hyperparameters.fit: the robust
  /// start and the hyperparameter fit take subsamples in this process). It takes no groups
  /// (their set gains read B in this process), and the flip search's ball sweeps are skipped
  /// (they run only for n <= max_ball_samples). The fitted
  /// model holds no training data: Predict and PredictCovariance refuse; save it with
  /// SaveModelFromRanks (io/model_io.h), which a single process can load and predict from.
  bool Fit(const RankSamples& samples, Summary* summary,
           const Eigen::VectorXd& initial_leverage = Eigen::VectorXd());

  /// No optimisation: condition on the data with the given leverages (in [-1, 1]; -1 makes a
  /// negative example) and the current kernel.
  bool Condition(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
                 const Eigen::VectorXd& leverage, std::string* error);

  /// Mean and variances at test inputs (test leverage 1). Requires Fit or Condition.
  bool Predict(const Eigen::MatrixXd& test_inputs, Prediction* prediction,
               std::string* error) const;
  /// The mean alone (n* x m): no solve with the factor, so a fraction of Predict's cost when the
  /// test set is large (the variances need one solve per test point).
  bool PredictMean(const Eigen::MatrixXd& test_inputs, Eigen::MatrixXd* mean,
                   std::string* error) const;

  /// The joint predictive covariance of the latent function at the test inputs (n* x n*, test
  /// leverage 1; add the noise variance on the diagonal for noisy observations): k(X*, X*) -
  /// K*^T K^-1 K*, Rasmussen & Williams Eq. (2.24). Its diagonal equals Predict's variance up to
  /// rounding. Dense and CHOLMOD models only (false and *error on the full-scale model, whose
  /// cross-covariance is never formed); costs n* solves and n*^2 memory.
  bool PredictCovariance(const Eigen::MatrixXd& test_inputs, Eigen::MatrixXd* covariance,
                         std::string* error) const;

  const Kernel& kernel() const { return kernel_; }
  const Options& options() const { return options_; }
  const Eigen::VectorXd& leverage() const { return leverage_; }
  const Eigen::MatrixXd& inputs() const { return inputs_; }
  /// Training outputs as given (not centred).
  const Eigen::MatrixXd& outputs() const { return outputs_; }
  /// The groups of the last Fit (empty: none, or Condition).
  const std::vector<int>& groups() const { return groups_; }
  /// Per-output offset subtracted before fitting (zeros unless centre_outputs).
  const Eigen::RowVectorXd& output_offset() const { return output_offset_; }
  /// Per-output scale s_j over the first output's (OutputScale; ones for one output or kShared):
  /// the likelihood holds (outputs - PriorMean) / s_j, and output j's variances are the kernel's
  /// times s_j^2.
  const Eigen::RowVectorXd& output_scale() const { return output_scale_; }
  /// The prior mean at `inputs` (q x d): q x m, output_offset() plus the plane's slopes (kLinear).
  Eigen::MatrixXd PriorMean(const Eigen::MatrixXd& inputs) const;
  bool is_conditioned() const { return likelihood_ != nullptr || vecchia_ != nullptr; }
  /// The samples on the ranks this model was fitted on (handle 0: it holds its data here).
  const RankSamples& rank_samples() const { return rank_samples_; }
  /// Replaces Options::should_stop, for a model that was loaded or fitted already: Predict polls
  /// it between its batches of test points and fails with kCancelledMessage once it returns true.
  void set_should_stop(std::function<bool()> should_stop);

 private:
  /// fitting: the memory check allows for the support the hyperparameter fit may widen to.
  bool Prepare(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs, bool fitting,
               std::string* error);
  bool FitUnguarded(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs, Summary* summary,
                    const Eigen::VectorXd& initial_leverage);
  bool PrepareOnRanks(const RankSamples& samples, std::string* error);
  /// The kernel the memory check estimates at: the start's, or with fitting and fitted
  /// hyperparameters the widest support the fit may reach (radius_for_neighbours(kernel, cap)).
  Kernel KernelToEstimate(const std::function<double(const Kernel&, double)>& radius_for_neighbours,
                          bool fitting) const;
  /// Fit's work once the likelihood is set up (Prepare or PrepareOnRanks).
  bool FitPrepared(Summary* summary, const Eigen::VectorXd& initial_leverage,
                   std::chrono::steady_clock::time_point started);
  bool ConditionUnguarded(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
                          const Eigen::VectorXd& leverage, std::string* error);
  bool PredictUnguarded(const Eigen::MatrixXd& test_inputs, bool with_variance,
                        Prediction* prediction, std::string* error) const;
  bool CheckTestInputs(const Eigen::MatrixXd& test_inputs, std::string* error) const;
  /// options_.likelihood with options_.should_stop when it has none of its own.
  LikelihoodOptions LikelihoodOptionsWithStop() const;
  /// Whether the model is the nearest-neighbour one (Prepare decides: kVecchia, or kAuto with a
  /// global kernel on more than full_scale_above samples and no groups).
  bool uses_vecchia() const { return nearest_neighbour_; }
  /// The nearest-neighbour model (leveraged_gp_vecchia.cc): its fit on inputs_ and outputs_
  /// (centred by output_offset_), its conditioning on leverage_, and its predictions.
  bool FitVecchia(Summary* summary, const Eigen::VectorXd& initial_leverage,
                  std::chrono::steady_clock::time_point started);
  bool ConditionVecchia(std::string* error);
  bool PredictVecchia(const Eigen::MatrixXd& test_inputs, bool with_variance,
                      Prediction* prediction, std::string* error) const;
  Kernel kernel_;
  Options options_;
  Eigen::MatrixXd inputs_;
  Eigen::MatrixXd outputs_;
  Eigen::RowVectorXd output_offset_;
  Eigen::RowVectorXd output_scale_;
  /// The outputs as the likelihood holds them: (outputs_ - PriorMean(inputs_)) / output_scale_.
  Eigen::MatrixXd ScaledResiduals() const;
  /// A prediction in the likelihood's units (mean m columns; shared latent variance) to the
  /// outputs' units.
  void ToOutputUnits(const Eigen::MatrixXd& test_inputs, const Eigen::MatrixXd& mean,
                     const Eigen::VectorXd* variance, Prediction* prediction) const;
  /// kLinear: d x m slopes of the prior mean (empty for kConstant).
  Eigen::MatrixXd mean_slopes_;
  Eigen::VectorXd leverage_;
  std::vector<int> groups_;
  std::unique_ptr<MarginalLikelihood> likelihood_;
  std::unique_ptr<VecchiaPredictor> vecchia_;
  bool nearest_neighbour_ = false;
  RankSamples rank_samples_;
};

}  // namespace levgp

#endif  // LEVGP_MODEL_LEVERAGED_GP_H_
