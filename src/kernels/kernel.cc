#include "levgp/kernels/kernel.h"

#include <cmath>
#include <limits>
#include <sstream>

#include "kernels/enum_names.h"

namespace levgp {
namespace {

constexpr double kHalfPi = 1.57079632679489661923;
constexpr double kSqrt3 = 1.73205080756887729353;
constexpr double kSqrt5 = 2.23606797749978969641;

// Wendland's phi_{l,k}(r) = (1 - r)^(l + k) P_k(r) on [0, 1], with P_k(0) normalised so that phi(0)
// = 1. Coefficients of P_k in increasing powers of r (Wendland 1995; Rasmussen & Williams
// Eq. 4.21).
int WendlandPolynomial(int k, int l, double* c) {
  const double L = l;
  switch (k) {
    case 0:
      c[0] = 1.0;
      return 1;
    case 1:
      c[0] = 1.0;
      c[1] = L + 1.0;
      return 2;
    case 2:
      c[0] = 1.0;
      c[1] = (3.0 * L + 6.0) / 3.0;
      c[2] = (L * L + 4.0 * L + 3.0) / 3.0;
      return 3;
    default:
      c[0] = 1.0;
      c[1] = (15.0 * L + 45.0) / 15.0;
      c[2] = (6.0 * L * L + 36.0 * L + 45.0) / 15.0;
      c[3] = (L * L * L + 9.0 * L * L + 23.0 * L + 15.0) / 15.0;
      return 4;
  }
}

int WendlandL(int k, int d) { return d / 2 + k + 1; }

// "matern12", "matern32", "matern52" for smoothness 0, 1, 2 (nu = smoothness + 1/2).
std::string MaternName(int smoothness) {
  return "matern" + std::to_string(2 * smoothness + 1) + "2";
}

bool PositiveFinite(double v) { return std::isfinite(v) && v > 0.0; }

constexpr internal::EnumName<KernelType> kKernelTypeNames[] = {
    {KernelType::kSquaredExponential, "se"},
    {KernelType::kWendland, "wendland"},
    {KernelType::kMatern, "matern"},
};
}  // namespace

const char* ToString(KernelType type) { return internal::NameOf(kKernelTypeNames, type); }

bool FromString(const std::string& text, KernelType* type) {
  return internal::ValueOf(kKernelTypeNames, text, type);
}

bool KernelFromName(const std::string& name, KernelType* type, int* smoothness) {
  for (int s = 0; s < 3; ++s) {
    if (name == MaternName(s)) {
      *type = KernelType::kMatern;
      *smoothness = s;
      return true;
    }
  }
  if (name == "matern" || !FromString(name, type)) return false;
  *smoothness = 1;
  return true;
}

namespace {
constexpr internal::EnumName<Modulation> kModulationNames[] = {
    {Modulation::kSmooth, "smooth"},
    {Modulation::kLinear, "linear"},
};
}  // namespace

const char* ToString(Modulation modulation) {
  return internal::NameOf(kModulationNames, modulation);
}

bool FromString(const std::string& text, Modulation* modulation) {
  return internal::ValueOf(kModulationNames, text, modulation);
}

double Modulate(Modulation modulation, double a, double b) {
  if (modulation == Modulation::kLinear) return 1.0 - std::abs(a - b);
  return std::cos(kHalfPi * (a - b));
}

double ModulateDerivative(Modulation modulation, double a, double b) {
  if (modulation == Modulation::kLinear) {
    if (a > b) return -1.0;
    if (a < b) return 1.0;
    return 0.0;
  }
  return -kHalfPi * std::sin(kHalfPi * (a - b));
}

ModulationTable::ModulationTable(Modulation modulation, const Eigen::VectorXd& leverage)
    : smooth_(modulation == Modulation::kSmooth), leverage_(leverage) {
  if (!smooth_) return;
  cos_ = (kHalfPi * leverage.array()).cos();
  sin_ = (kHalfPi * leverage.array()).sin();
}

Kernel Kernel::SquaredExponential(double signal_variance, double length_scale2,
                                  double noise_variance) {
  Kernel k;
  k.type_ = KernelType::kSquaredExponential;
  k.signal_variance_ = signal_variance;
  k.length_scale2_ = length_scale2;
  k.noise_variance_ = noise_variance;
  return k;
}

Kernel Kernel::Wendland(double signal_variance, double support_radius, double noise_variance,
                        int smoothness) {
  Kernel k;
  k.type_ = KernelType::kWendland;
  k.signal_variance_ = signal_variance;
  k.support_radius_ = support_radius;
  k.noise_variance_ = noise_variance;
  k.smoothness_ = smoothness;
  return k;
}

Kernel Kernel::Matern(double signal_variance, double length_scale2, double noise_variance,
                      int smoothness) {
  Kernel k = SquaredExponential(signal_variance, length_scale2, noise_variance);
  k.type_ = KernelType::kMatern;
  k.smoothness_ = smoothness;
  return k;
}

std::string Kernel::Name() const {
  return type_ == KernelType::kMatern ? MaternName(smoothness_) : ToString(type_);
}

Kernel Kernel::Of(KernelType type, double signal_variance, double scale, double noise_variance,
                  int smoothness) {
  switch (type) {
    case KernelType::kWendland:
      return Wendland(signal_variance, scale, noise_variance, smoothness);
    case KernelType::kMatern:
      return Matern(signal_variance, scale, noise_variance, smoothness);
    default:
      return SquaredExponential(signal_variance, scale, noise_variance);
  }
}

std::vector<std::string> Kernel::HyperparameterNames() const {
  std::vector<std::string> names = {"g2", type_ == KernelType::kWendland ? "radius" : "l2"};
  for (size_t i = 0; i < input_scales_.size(); ++i)
    names.push_back("scale" + std::to_string(i + 1));
  names.push_back("w2");
  return names;
}

Eigen::VectorXd Kernel::LogHyperparameters() const {
  Eigen::VectorXd v(NumHyperparameters());
  int i = 0;
  v[i++] = std::log(signal_variance_);
  v[i++] = std::log(type_ == KernelType::kWendland ? support_radius_ : length_scale2_);
  for (double s : input_scales_) v[i++] = std::log(s);
  v[i++] = std::log(noise_variance_);
  return v;
}

void Kernel::SetLogHyperparameters(const Eigen::VectorXd& log_hyper) {
  int i = 0;
  signal_variance_ = std::exp(log_hyper[i++]);
  const double second = std::exp(log_hyper[i++]);
  if (type_ == KernelType::kWendland) {
    support_radius_ = second;
  } else {
    length_scale2_ = second;
  }
  for (double& s : input_scales_) s = std::exp(log_hyper[i++]);
  noise_variance_ = std::exp(log_hyper[i++]);
}

bool Kernel::IsValid(int input_dim, std::string* error) const {
  auto fail = [error](const std::string& what) {
    if (error) *error = what;
    return false;
  };
  if (!PositiveFinite(signal_variance_))
    return fail("signal variance g2 must be positive and finite");
  if (type_ != KernelType::kWendland && !PositiveFinite(length_scale2_))
    return fail("squared length scale l2 must be positive and finite");
  if (type_ == KernelType::kWendland && !PositiveFinite(support_radius_))
    return fail("support radius must be positive and finite");
  if (!std::isfinite(noise_variance_) || noise_variance_ < 0.0)
    return fail("noise variance w2 must be finite and non-negative");
  if (type_ == KernelType::kWendland && (smoothness_ < 0 || smoothness_ > 3))
    return fail("Wendland smoothness must be 0, 1, 2 or 3, got " + std::to_string(smoothness_));
  if (type_ == KernelType::kMatern && (smoothness_ < 0 || smoothness_ > 2))
    return fail("Matern smoothness must be 0, 1 or 2 (nu = 1/2, 3/2, 5/2), got " +
                std::to_string(smoothness_));
  for (size_t i = 0; i < input_scales_.size(); ++i) {
    if (!PositiveFinite(input_scales_[i]))
      return fail("input scale " + std::to_string(i + 1) + " must be positive and finite");
  }
  if (input_dim > 0 && !input_scales_.empty() &&
      static_cast<int>(input_scales_.size()) != input_dim) {
    std::ostringstream s;
    s << "ARD needs one input scale per input dimension: " << input_scales_.size() << " scales for "
      << input_dim << " dimensions";
    return fail(s.str());
  }
  return true;
}

double Kernel::SupportRadius() const {
  if (type_ != KernelType::kWendland) return std::numeric_limits<double>::infinity();
  double largest_scale = 1.0;
  for (double s : input_scales_) largest_scale = std::max(largest_scale, s);
  return support_radius_ * (input_scales_.empty() ? 1.0 : largest_scale);
}

double Kernel::Profile(double r, int d) const {
  if (type_ == KernelType::kSquaredExponential) return std::exp(-0.5 * r * r);
  if (type_ == KernelType::kMatern) {
    if (smoothness_ == 0) return std::exp(-r);
    if (smoothness_ == 1) return (1.0 + kSqrt3 * r) * std::exp(-kSqrt3 * r);
    return (1.0 + kSqrt5 * r + (5.0 / 3.0) * r * r) * std::exp(-kSqrt5 * r);
  }
  if (r >= 1.0) return 0.0;
  double c[4];
  const int l = WendlandL(smoothness_, d);
  const int terms = WendlandPolynomial(smoothness_, l, c);
  double p = 0.0;
  for (int i = terms - 1; i >= 0; --i) p = p * r + c[i];
  return std::pow(1.0 - r, l + smoothness_) * p;
}

double Kernel::ProfileDerivative(double r, int d) const {
  if (type_ == KernelType::kSquaredExponential) return -r * std::exp(-0.5 * r * r);
  if (type_ == KernelType::kMatern) {
    if (smoothness_ == 0) return -std::exp(-r);
    if (smoothness_ == 1) return -3.0 * r * std::exp(-kSqrt3 * r);
    return -(5.0 / 3.0) * r * (1.0 + kSqrt5 * r) * std::exp(-kSqrt5 * r);
  }
  if (r >= 1.0) return 0.0;
  double c[4];
  const int l = WendlandL(smoothness_, d);
  const int terms = WendlandPolynomial(smoothness_, l, c);
  double p = 0.0, dp = 0.0;
  for (int i = terms - 1; i >= 0; --i) {
    dp = dp * r + p;
    p = p * r + c[i];
  }
  const int e = l + smoothness_;
  return std::pow(1.0 - r, e - 1) * ((1.0 - r) * dp - e * p);
}

double Kernel::ScaledDistance(const double* x, const double* y, int d) const {
  double s2 = 0.0;
  for (int i = 0; i < d; ++i) {
    double diff = x[i] - y[i];
    if (!input_scales_.empty()) diff /= input_scales_[i];
    s2 += diff * diff;
  }
  const double length =
      type_ == KernelType::kWendland ? support_radius_ : std::sqrt(length_scale2_);
  return std::sqrt(s2) / length;
}

double Kernel::Evaluate(const double* x, const double* y, int d) const {
  return signal_variance_ * Profile(ScaledDistance(x, y, d), d);
}

double Kernel::EvaluateWithGradient(const double* x, const double* y, int d,
                                    double* gradient) const {
  const double value = Evaluate(x, y, d);
  GradientGivenValue(x, y, d, value, gradient);
  return value;
}

double Kernel::Length() const {
  return type_ == KernelType::kWendland ? support_radius_ : std::sqrt(length_scale2_);
}

void Kernel::GradientGivenValue(const double* x, const double* y, int d, double value,
                                double* gradient) const {
  const double r = ScaledDistance(x, y, d);
  if (input_scales_.empty()) {
    GradientAtScaledDifference(nullptr, r, d, value, gradient);
    return;
  }
  const double length = Length();
  double a[16];
  std::vector<double> wide;
  double* scaled = a;
  if (d > 16) {
    wide.resize(d);
    scaled = wide.data();
  }
  for (int i = 0; i < d; ++i) scaled[i] = (x[i] - y[i]) / (input_scales_[i] * length);
  GradientAtScaledDifference(scaled, r, d, value, gradient);
}

void Kernel::GradientAtScaledDifference(const double* a, double r, int d, double value,
                                        double* gradient) const {
  // d phi / d r: -r phi for the squared exponential, from the value; Wendland's and Matern's
  // from the profile.
  const double dphi = type_ == KernelType::kSquaredExponential
                          ? -r * value
                          : signal_variance_ * ProfileDerivative(r, d);
  gradient[0] = value;
  // r = D / length: d r / d log(length) = -r; SE and Matern are parametrised by l2 = length^2.
  const double dlength = -dphi * r;
  gradient[1] = type_ == KernelType::kWendland ? dlength : 0.5 * dlength;
  if (!input_scales_.empty()) {
    for (int i = 0; i < d; ++i) {
      // d r / d log(scale_i) = -a_i^2 / r.
      gradient[2 + i] = r == 0.0 ? 0.0 : -dphi * a[i] * a[i] / r;
    }
  }
}

Eigen::MatrixXd ScaledInputs(const Eigen::MatrixXd& inputs, const Kernel& kernel) {
  Eigen::MatrixXd scaled = inputs;
  for (size_t c = 0; c < kernel.input_scales().size(); ++c)
    scaled.col(static_cast<Eigen::Index>(c)) /= kernel.input_scales()[c];
  return scaled;
}

}  // namespace levgp
