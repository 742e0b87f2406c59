#include "levgp/optim/penalty.h"

#include <cmath>

#include "kernels/enum_names.h"

namespace levgp {

namespace {
constexpr internal::EnumName<Regularizer> kRegularizerNames[] = {
    {Regularizer::kL1, "l1"},
    {Regularizer::kL2, "l2"},
    {Regularizer::kNone, "none"},
};
}  // namespace

const char* ToString(Regularizer regularizer) {
  return internal::NameOf(kRegularizerNames, regularizer);
}

bool FromString(const std::string& text, Regularizer* regularizer) {
  return internal::ValueOf(kRegularizerNames, text, regularizer);
}

bool Penalty::IsValid(std::string* error) const {
  if (lambda >= 0.0 && std::isfinite(lambda)) return true;
  if (error) *error = "lambda must be finite and >= 0";
  return false;
}

}  // namespace levgp
