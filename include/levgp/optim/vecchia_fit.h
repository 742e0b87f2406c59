// The robust fit of the nearest-neighbour (Vecchia) leveraged GP, every step on every sample:
//   1. the hyperparameters by maximum Vecchia likelihood (Ceres) on the current inliers S alone;
//   2. every sample's leave-one-out residual, kriged from its nearest inliers under that kernel,
//      standardised by its predictive sd: z_i = (y_i - mu_i) / sqrt(var_i + w2);
//   3. S = the samples with |z_i| within flag_threshold robust sds (1.4826 MAD of the inliers' z);
// repeated until S stops changing (concentration steps, as least trimmed squares'). At binary
// leverages the flagged samples (g = 0) are a GP of their own, independent of the inliers', so the
// inliers' model is exactly the GP on S: flagged samples shape neither the kernel nor the
// predictions (the lesson of the real handwriting and satellite data).
#ifndef LEVGP_OPTIM_VECCHIA_FIT_H_
#define LEVGP_OPTIM_VECCHIA_FIT_H_

#include <functional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "levgp/export.h"
#include "levgp/kernels/kernel.h"
#include "levgp/likelihood/vecchia_likelihood.h"
#include "levgp/optim/hyperparameter_fit.h"

namespace levgp {

class LEVGP_EXPORT VecchiaFit {
 public:
  struct LEVGP_EXPORT Options {
    /// The likelihood's neighbours, ordering and threads.
    VecchiaOptions vecchia;
    /// Inliers each leave-one-out residual is kriged from.
    int residual_neighbours = 30;
    bool fit_hyperparameters = true;
    HyperparameterFit::Options hyperparameter_fit;
    /// False: no flags (every leverage 1), the plain nearest-neighbour GP.
    bool robust = true;
    /// In robust standard deviations of the inliers' standardised residuals: 3.89 is the
    /// two-sided 1e-4 quantile of a normal law (10 false flags in 10^5 clean Gaussian samples).
    double flag_threshold = 3.89;
    /// Concentration steps at most; each refits the hyperparameters.
    int max_rounds = 6;
    /// Polled between steps and inside every likelihood evaluation.
    std::function<bool()> should_stop;

    bool IsValid(std::string* error) const;
  };

  struct LEVGP_EXPORT Round {
    int flagged = 0;  ///< Samples outside S after the round.
    int changed = 0;  ///< Samples whose flag the round changed.
    double log_marginal_likelihood = 0.0;  ///< Vecchia L of S under the round's kernel.
    double residual_scale = 0.0;           ///< 1.4826 MAD of the inliers' z.
  };

  struct LEVGP_EXPORT Summary {
    bool success = false;
    std::string message = "Fit was not called.";
    bool cancelled = false;
    std::vector<Round> rounds;
    std::vector<HyperparameterFit::Summary> hyperparameters;
    int flagged = 0;
    /// Whether the last round changed no flag (false: max_rounds ended the steps).
    bool converged = false;
    double final_log_marginal_likelihood = 0.0;  ///< Vecchia L of the inliers, final kernel.
    double seconds = 0.0;
    std::string BriefReport() const;
  };

  VecchiaFit() = default;
  explicit VecchiaFit(const Options& options) : options_(options) {}

  /// inputs n x d, outputs n x m (centred). *kernel: the start in, the inliers' kernel out;
  /// *leverage: n values in {0, 1}. False (summary->message) on invalid input or numerical failure.
  bool Fit(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs, Modulation modulation,
           Kernel* kernel, Eigen::VectorXd* leverage, Summary* summary) const;

 private:
  Options options_;
};

/// Standardised leave-one-out residuals of every sample under `kernel`, each kriged from its
/// `neighbours` nearest samples with inlier[j] true (itself excluded): n values,
/// sqrt(mean_o z_io^2) for m outputs. False (with *error) on a numerical failure.
LEVGP_EXPORT bool NeighbourResiduals(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
                                     const std::vector<char>& inlier, const Kernel& kernel,
                                     Modulation modulation, int neighbours, int threads,
                                     Eigen::VectorXd* z, std::string* error);

}  // namespace levgp

#endif  // LEVGP_OPTIM_VECCHIA_FIT_H_
