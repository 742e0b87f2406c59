// The penalty of the leverage objective F(g) = -L(g) + lambda R(g) (Eqs. 9-10 of the paper), shared
// by every leverage search: PLM over the box and the binary flip search (which takes l1 only, where
// R counts the flagged samples).
#ifndef LEVGP_OPTIM_PENALTY_H_
#define LEVGP_OPTIM_PENALTY_H_

#include <string>

#include "levgp/export.h"

namespace levgp {

/// The penalty R(g) of the leverage objective (Eq. 9: l1).
enum class Regularizer {
  kL1,    ///< lambda sum(1 - g_i): sparse g - 1, the paper's method.
  kL2,    ///< lambda/2 sum (1 - g_i)^2: damped, not sparse.
  kNone,  ///< Only the box constraint.
};
LEVGP_EXPORT const char* ToString(Regularizer regularizer);
/// Accepts "l1", "l2", "none".
LEVGP_EXPORT bool FromString(const std::string& text, Regularizer* regularizer);

/// The default lambda of every method. L is a log density, so lambda is the log-likelihood a sample
/// must gain to leave leverage 1 (to be flagged, at binary leverages); 2 is about the log prior
/// odds of a 12 % outlier share. Until 24 December 2026 PLM defaulted to 1 and the flip search to
/// 2; the paper's comparisons (the RLfD-l1, -l2 and -No learners) still run PLM at 1.
inline constexpr double kDefaultLambda = 2.0;

/// R and its weight.
struct LEVGP_EXPORT Penalty {
  Regularizer regularizer = Regularizer::kL1;
  /// Dimensionless (a log density ratio); raise it to flag fewer samples.
  double lambda = kDefaultLambda;

  bool IsValid(std::string* error) const;
};

}  // namespace levgp

#endif  // LEVGP_OPTIM_PENALTY_H_
