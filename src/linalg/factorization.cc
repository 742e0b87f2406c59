#include "levgp/linalg/factorization.h"

#include <algorithm>
#include <cmath>
#include <sstream>

#include "kernels/parallel.h"
#include "levgp/linalg/cholmod_cholesky.h"
#include "levgp/linalg/dense_cholesky.h"
#include "levgp/linalg/low_rank_update.h"
#ifdef LEVGP_HAVE_MUMPS
#include "levgp/linalg/mumps_cholesky.h"
#endif

namespace levgp {

const char* ToString(SolverType type) {
  switch (type) {
    case SolverType::kDense:
      return "dense";
    case SolverType::kCholmod:
      return "cholmod";
    case SolverType::kFullScale:
      return "full-scale";
    case SolverType::kMumps:
      return "mumps";
    case SolverType::kVecchia:
      return "vecchia";
    default:
      return "auto";
  }
}

bool FromString(const std::string& text, SolverType* type) {
  if (text == "dense") {
    *type = SolverType::kDense;
  } else if (text == "cholmod") {
    *type = SolverType::kCholmod;
  } else if (text == "full-scale") {
    *type = SolverType::kFullScale;
  } else if (text == "mumps") {
    *type = SolverType::kMumps;
  } else if (text == "vecchia") {
    *type = SolverType::kVecchia;
  } else if (text == "auto") {
    *type = SolverType::kAuto;
  } else {
    return false;
  }
  return true;
}

std::unique_ptr<Factorization> Factorization::Create(SolverType type) {
  if (type == SolverType::kCholmod) return std::make_unique<CholmodCholesky>();
  if (type == SolverType::kFullScale) return std::make_unique<LowRankUpdatedCholesky>();
  if (type == SolverType::kMumps) {
#ifdef LEVGP_HAVE_MUMPS
    return std::make_unique<MumpsCholesky>();
#else
    return nullptr;
#endif
  }
  return std::make_unique<DenseCholesky>();
}

bool Factorization::StopRequested() const { return internal::AsksToStop(should_stop_); }

Eigen::VectorXd Factorization::ProbeDiagonal(const std::vector<int>& colour, int colours,
                                             const Eigen::VectorXd& sign, int block,
                                             const std::function<bool()>& should_stop) const {
  const int n = static_cast<int>(colour.size());
  Eigen::VectorXd diagonal(n);
  for (int first = 0; first < colours; first += block) {
    if (should_stop && should_stop()) return Eigen::VectorXd();
    const int width = std::min(block, colours - first);
    Eigen::MatrixXd probes = Eigen::MatrixXd::Zero(n, width);
    for (int i = 0; i < n; ++i) {
      const int c = colour[i] - first;
      if (c >= 0 && c < width) probes(i, c) = sign[i];
    }
    const Eigen::MatrixXd solved = Solve(probes);
    for (int i = 0; i < n; ++i) {
      const int c = colour[i] - first;
      if (c >= 0 && c < width) diagonal[i] = sign[i] * solved(i, c);
    }
  }
  return diagonal;
}

bool RetryWithJitter(double mean_diagonal,
                     const std::function<bool(double added, std::string* error)>& factorize,
                     double* jitter, std::string* error) {
  *jitter = 0.0;
  std::string first_error;
  if (factorize(0.0, &first_error)) return true;
  if (!(mean_diagonal > 0.0) || !std::isfinite(mean_diagonal)) mean_diagonal = 1.0;
  for (double scale = 1e-10; scale <= 1.0001e-4; scale *= 10.0) {
    std::string retry_error;
    if (factorize(scale * mean_diagonal, &retry_error)) {
      *jitter = scale * mean_diagonal;
      return true;
    }
  }
  if (error) {
    std::ostringstream s;
    s << first_error << "; still not positive definite with a diagonal jitter of up to 1e-4 x "
      << mean_diagonal;
    *error = s.str();
  }
  return false;
}

bool FactorizeWithJitter(Factorization* factorization, const SparseMatrix& lower, double* jitter,
                         std::string* error) {
  const int n = static_cast<int>(lower.rows());
  double mean_diagonal = 0.0;
  for (int j = 0; j < n; ++j) mean_diagonal += lower.coeff(j, j);
  mean_diagonal = n > 0 ? std::abs(mean_diagonal) / n : 1.0;
  SparseMatrix shifted;
  return RetryWithJitter(
      mean_diagonal,
      [&](double added, std::string* attempt_error) {
        if (added == 0.0) return factorization->Factorize(lower, attempt_error);
        shifted = lower;
        for (int j = 0; j < n; ++j) shifted.coeffRef(j, j) += added;
        return factorization->Factorize(shifted, attempt_error);
      },
      jitter, error);
}

}  // namespace levgp
