// Base (positive semi-definite) kernels and the leverage modulation of the paper.
//
// The leveraged kernel of sample pair (i, j) is
//   k(x_i, x_j) = M(g_i, g_j) * k_psd(x_i, x_j)   (+ noise_variance on the diagonal, i == j),
// with the modulation M of Eq. (2) (smooth, cos(pi/2 (g_i - g_j))) or Eq. (1) (linear, 1 - |g_i -
// g_j|). Every base kernel here is radial: k_psd = signal_variance * phi(r), r = scaled distance,
// so every hyperparameter gradient follows from phi and phi'.
#ifndef LEVGP_KERNELS_KERNEL_H_
#define LEVGP_KERNELS_KERNEL_H_

#include <Eigen/Core>
#include <string>
#include <vector>

#include "levgp/export.h"

namespace levgp {

/// The base kernel k_psd.
enum class KernelType {
  kSquaredExponential,  ///< Eq. (3): g2 exp(-0.5 ||x - x'||^2 / l2); dense K.
  kWendland,            ///< Compactly supported Wendland phi_{l,k}(||x - x'|| / radius); sparse K.
  kMatern,  ///< Matern with nu = smoothness + 1/2 (1/2, 3/2, 5/2), r = ||x - x'|| / sqrt(l2).
};
LEVGP_EXPORT const char* ToString(KernelType type);
/// Accepts "se", "wendland" and "matern" (the model file's spellings). Returns false on anything
/// else.
LEVGP_EXPORT bool FromString(const std::string& text, KernelType* type);

/// The kernel a user names ("se", "wendland", "matern12", "matern32", "matern52"; Kernel::Name()
/// is the inverse): its type and smoothness (Matern's nu - 1/2; 1 for the others). False on
/// anything else.
LEVGP_EXPORT bool KernelFromName(const std::string& name, KernelType* type, int* smoothness);

/// The leverage modulation M(g_i, g_j) of the kernel.
enum class Modulation {
  kSmooth,  ///< Eq. (2): cos(pi/2 (g_i - g_j)); the default.
  kLinear,  ///< Eq. (1): 1 - |g_i - g_j|; kept for comparison (kink at g_i = g_j).
};
LEVGP_EXPORT const char* ToString(Modulation modulation);
/// Accepts "smooth" and "linear".
LEVGP_EXPORT bool FromString(const std::string& text, Modulation* modulation);

/// M(a, b) of Eq. (1) or (2).
LEVGP_EXPORT double Modulate(Modulation modulation, double a, double b);
/// dM(a, b)/da. For the linear modulation at a == b (the kink) this returns 0, the centre of the
/// subdifferential, which is also what makes g = 1 a stationary point there.
LEVGP_EXPORT double ModulateDerivative(Modulation modulation, double a, double b);

/// M and dM of all pairs of one leverage vector. For the smooth modulation it keeps cos and sin of
/// (pi/2) g_i per sample, since cos(h(a - b)) = cos(ha) cos(hb) + sin(ha) sin(hb): two products per
/// pair instead of a cos (and two sines for the derivatives), which at n = 100,000 were a tenth of
/// an objective evaluation. Agrees with Modulate/ModulateDerivative to rounding (absolute 1e-16).
class LEVGP_EXPORT ModulationTable {
 public:
  ModulationTable(Modulation modulation, const Eigen::VectorXd& leverage);
  /// M(g_i, g_j).
  double Value(int i, int j) const {
    return smooth_ ? cos_[i] * cos_[j] + sin_[i] * sin_[j]
                   : Modulate(Modulation::kLinear, leverage_[i], leverage_[j]);
  }
  /// dM(g_i, g_j)/dg_i: -(pi/2) (sin(ha) cos(hb) - cos(ha) sin(hb)) when smooth.
  double Derivative(int i, int j) const {
    return smooth_ ? -1.57079632679489661923 * (sin_[i] * cos_[j] - cos_[i] * sin_[j])
                   : ModulateDerivative(Modulation::kLinear, leverage_[i], leverage_[j]);
  }

 private:
  bool smooth_;
  const Eigen::VectorXd& leverage_;
  Eigen::VectorXd cos_, sin_;
};

/// A radial base kernel with its hyperparameters. Hyperparameters are positive and optimised in log
/// space; the order of LogHyperparameters() is: signal_variance, length_scale2 (SE, Matern) or
/// support_radius (Wendland), then one log scale per input dimension when ARD is on, then
/// noise_variance.
class LEVGP_EXPORT Kernel {
 public:
  /// Squared exponential, Eq. (3). Defaults give a unit-scale kernel.
  static Kernel SquaredExponential(double signal_variance, double length_scale2,
                                   double noise_variance);
  /// Wendland phi_{l,k} with l = floor(d/2) + k + 1, positive definite in dimension d (the data's).
  /// smoothness k in 0..3; k = 1 gives (1 - r)^4_+ (4r + 1) for d <= 3.
  static Kernel Wendland(double signal_variance, double support_radius, double noise_variance,
                         int smoothness = 1);
  /// Matern with nu = smoothness + 1/2: smoothness 0 is the exponential kernel exp(-r) (rough
  /// fields: ore grades, soil, rainfall), 1 is (1 + sqrt(3) r) exp(-sqrt(3) r), 2 is
  /// (1 + sqrt(5) r + 5 r^2 / 3) exp(-sqrt(5) r); r = ||x - x'|| / sqrt(length_scale2). Positive
  /// definite in every dimension; as nu grows it tends to the squared exponential.
  static Kernel Matern(double signal_variance, double length_scale2, double noise_variance,
                       int smoothness = 1);
  /// One of the above by type: `scale` is length_scale2 (SE, Matern) or the support radius
  /// (Wendland); smoothness is ignored by the squared exponential.
  static Kernel Of(KernelType type, double signal_variance, double scale, double noise_variance,
                   int smoothness);

  KernelType type() const { return type_; }
  /// Wendland's k (0..3) or Matern's nu - 1/2 (0..2); unused by the squared exponential.
  int smoothness() const { return smoothness_; }
  /// The name users and the CLI give the kernel: "se", "wendland", or "matern12", "matern32",
  /// "matern52" by smoothness.
  std::string Name() const;
  double signal_variance() const { return signal_variance_; }
  double length_scale2() const { return length_scale2_; }
  double support_radius() const { return support_radius_; }
  double noise_variance() const { return noise_variance_; }
  void set_signal_variance(double v) { signal_variance_ = v; }
  void set_length_scale2(double v) { length_scale2_ = v; }
  void set_support_radius(double v) { support_radius_ = v; }
  void set_noise_variance(double v) { noise_variance_ = v; }

  /// Automatic relevance determination: one positive factor per input dimension that divides that
  /// coordinate before the distance is taken (demonstration states mix metres and radians).
  /// Empty (the default) means all ones and adds no hyperparameters.
  const std::vector<double>& input_scales() const { return input_scales_; }
  void set_input_scales(const std::vector<double>& scales) { input_scales_ = scales; }

  /// Short names in the order of LogHyperparameters(): "g2", "l2" | "radius", ["scale1", ...],
  /// "w2".
  std::vector<std::string> HyperparameterNames() const;
  int NumHyperparameters() const { return static_cast<int>(HyperparameterNames().size()); }
  Eigen::VectorXd LogHyperparameters() const;
  void SetLogHyperparameters(const Eigen::VectorXd& log_hyper);
  /// Index of the noise variance in LogHyperparameters() (always the last).
  int NoiseIndex() const { return NumHyperparameters() - 1; }

  /// Checks positivity and finiteness of every hyperparameter, the smoothness range and, when
  /// input_dim > 0, that ARD scales match it. Names the bad field in *error.
  bool IsValid(int input_dim, std::string* error) const;

  /// Distance beyond which k_psd is exactly zero (in unscaled input units when ARD is off);
  /// infinity for the squared exponential.
  double SupportRadius() const;
  bool IsCompact() const { return type_ == KernelType::kWendland; }

  /// k_psd(x, y) for points of dimension d.
  double Evaluate(const double* x, const double* y, int d) const;
  /// k_psd(x, y) and its derivatives with respect to every log hyperparameter except the noise
  /// (the noise does not enter k_psd); gradient must hold NumHyperparameters() - 1 values.
  double EvaluateWithGradient(const double* x, const double* y, int d, double* gradient) const;
  /// The gradient of EvaluateWithGradient when k_psd(x, y) = value is already known (a kernel
  /// matrix holds it): the squared-exponential kernel then needs no exponential, which was a
  /// fifth of a dense hyperparameter gradient.
  void GradientGivenValue(const double* x, const double* y, int d, double value,
                          double* gradient) const;

  /// The length that divides the ARD-scaled distance: sqrt(length_scale2) (SE, Matern) or the
  /// support radius (Wendland). r = ||(x - y) / scales|| / Length().
  double Length() const;
  /// The gradient of GradientGivenValue from the scaled difference a = (x - y) / (scales Length())
  /// (d values; r = ||a||) and value = k_psd there: for callers that keep points in those units
  /// (the nearest-neighbour likelihood), with no distance computed twice.
  void GradientAtScaledDifference(const double* a, double r, int d, double value,
                                  double* gradient) const;

  /// Profile phi(r) and dphi/dr of the radial part (signal variance excluded); r is the scaled
  /// distance. Public so that tests can check them against finite differences.
  double Profile(double r, int d) const;
  double ProfileDerivative(double r, int d) const;

 private:
  Kernel() = default;
  double ScaledDistance(const double* x, const double* y, int d) const;

  KernelType type_ = KernelType::kSquaredExponential;
  int smoothness_ = 1;
  double signal_variance_ = 1.0;
  double length_scale2_ = 1.0;
  double support_radius_ = 1.0;
  double noise_variance_ = 0.01;
  std::vector<double> input_scales_;
};

/// `inputs` (n x d) with every column divided by the kernel's ARD scale (unchanged without ARD):
/// the coordinates in which the kernel, its support and a taper are isotropic.
LEVGP_EXPORT Eigen::MatrixXd ScaledInputs(const Eigen::MatrixXd& inputs, const Kernel& kernel);

}  // namespace levgp

#endif  // LEVGP_KERNELS_KERNEL_H_
