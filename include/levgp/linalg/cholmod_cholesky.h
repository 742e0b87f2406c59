// Sparse Cholesky by CHOLMOD (supernodal). This header shows no CHOLMOD type: the implementation
// (src/linalg/cholmod_cholesky.cc) is the only file that includes cholmod.h.
#ifndef LEVGP_LINALG_CHOLMOD_CHOLESKY_H_
#define LEVGP_LINALG_CHOLMOD_CHOLESKY_H_

#include <memory>

#include "levgp/export.h"
#include "levgp/linalg/factorization.h"

namespace levgp {

/// Factorization by CHOLMOD's supernodal Cholesky, with the sparse inverse subset by Takahashi.
class LEVGP_EXPORT CholmodCholesky : public Factorization {
 public:
  /// Fill-reducing ordering of the symbolic analysis; exactly one is tried, so stats().ordering
  /// says which one was used. kAmd is also the fallback when the CHOLMOD build lacks METIS.
  enum class Ordering {
    kMetis,             ///< METIS nested dissection: the smallest factor on 2-D point clouds.
    kNestedDissection,  ///< CHOLMOD's own nested dissection (NESDIS, on top of METIS bisection).
    kAmd,               ///< Approximate minimum degree: fastest analysis, larger factor.
  };
  static const char* ToString(Ordering ordering);

  CholmodCholesky();  ///< Uses Ordering::kMetis.
  explicit CholmodCholesky(Ordering ordering);
  ~CholmodCholesky() override;
  CholmodCholesky(const CholmodCholesky&) = delete;
  CholmodCholesky& operator=(const CholmodCholesky&) = delete;

  bool AnalysePattern(const SparseMatrix& lower, std::string* error) override;
  bool Factorize(const SparseMatrix& lower, std::string* error) override;
  Eigen::MatrixXd Solve(const Eigen::MatrixXd& rhs) const override;
  double LogDeterminant() const override;
  /// Takahashi recurrences on the factor (see sparse_inverse_subset.h).
  SparseMatrix SparseInverseSubset() const override;
  const FactorizationStats& stats() const override;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace levgp

#endif  // LEVGP_LINALG_CHOLMOD_CHOLESKY_H_
