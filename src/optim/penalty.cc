#include "levgp/optim/penalty.h"

#include <cmath>

namespace levgp {

const char* ToString(Regularizer regularizer) {
  switch (regularizer) {
    case Regularizer::kL1:
      return "l1";
    case Regularizer::kL2:
      return "l2";
    default:
      return "none";
  }
}

bool FromString(const std::string& text, Regularizer* regularizer) {
  if (text == "l1") {
    *regularizer = Regularizer::kL1;
  } else if (text == "l2") {
    *regularizer = Regularizer::kL2;
  } else if (text == "none") {
    *regularizer = Regularizer::kNone;
  } else {
    return false;
  }
  return true;
}

bool Penalty::IsValid(std::string* error) const {
  if (lambda >= 0.0 && std::isfinite(lambda)) return true;
  if (error) *error = "lambda must be finite and >= 0";
  return false;
}

}  // namespace levgp
