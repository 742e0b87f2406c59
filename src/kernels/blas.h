// Thin wrappers over the reference BLAS interface (OpenBLAS on Debian) for the n x m products of the
// full-scale approximation: Eigen's own GEMM and TRSM ran them at about a tenth of OpenBLAS's speed
// on this machine (n = 20,000, m = 400). Column-major Eigen matrices only.
#ifndef LEVGP_SRC_KERNELS_BLAS_H_
#define LEVGP_SRC_KERNELS_BLAS_H_

#include <Eigen/Core>

extern "C" {
void dgemm_(const char* transa, const char* transb, const int* m, const int* n, const int* k,
            const double* alpha, const double* a, const int* lda, const double* b, const int* ldb,
            const double* beta, double* c, const int* ldc);
void dtrsm_(const char* side, const char* uplo, const char* transa, const char* diag, const int* m,
            const int* n, const double* alpha, const double* a, const int* lda, double* b,
            const int* ldb);
// OpenBLAS's thread control, weak: another BLAS (reference, BLIS) simply lacks it.
void openblas_set_num_threads(int threads) __attribute__((weak));
int openblas_get_num_threads() __attribute__((weak));
}

namespace levgp {
namespace internal {

/// C = beta C + alpha op(A) op(B), op = transpose when the flag is set. C must have the shape.
inline void Gemm(bool transpose_a, bool transpose_b, double alpha, const Eigen::MatrixXd& A,
                 const Eigen::MatrixXd& B, double beta, Eigen::MatrixXd* C) {
  const int m = static_cast<int>(C->rows()), n = static_cast<int>(C->cols());
  const int k = static_cast<int>(transpose_a ? A.rows() : A.cols());
  if (m == 0 || n == 0) return;
  const char ta = transpose_a ? 'T' : 'N', tb = transpose_b ? 'T' : 'N';
  const int lda = std::max<int>(1, static_cast<int>(A.rows()));
  const int ldb = std::max<int>(1, static_cast<int>(B.rows()));
  dgemm_(&ta, &tb, &m, &n, &k, &alpha, A.data(), &lda, B.data(), &ldb, &beta, C->data(), &m);
}

/// B <- B op(L)^-1 (solve X op(L) = B from the right), L lower triangular, non-unit.
inline void SolveLowerOnTheRight(const Eigen::MatrixXd& L, bool transpose, Eigen::MatrixXd* B) {
  const int m = static_cast<int>(B->rows()), n = static_cast<int>(B->cols());
  if (m == 0 || n == 0) return;
  const char side = 'R', uplo = 'L', trans = transpose ? 'T' : 'N', diag = 'N';
  const double one = 1.0;
  const int lda = static_cast<int>(L.rows());
  dtrsm_(&side, &uplo, &trans, &diag, &m, &n, &one, L.data(), &lda, B->data(), &m);
}

/// B <- L^-1 B (from the left), L lower triangular, non-unit.
inline void SolveLowerOnTheLeft(const Eigen::MatrixXd& L, Eigen::MatrixXd* B) {
  const int m = static_cast<int>(B->rows()), n = static_cast<int>(B->cols());
  if (m == 0 || n == 0) return;
  const char side = 'L', uplo = 'L', trans = 'N', diag = 'N';
  const double one = 1.0;
  const int lda = static_cast<int>(L.rows());
  dtrsm_(&side, &uplo, &trans, &diag, &m, &n, &one, L.data(), &lda, B->data(), &m);
}

/// One BLAS thread while it lives. Threads of our own that each call BLAS (CHOLMOD's concurrent
/// multi-column solves) would otherwise each wake OpenBLAS's whole team: four threads on two cores,
/// and the 400-column solve at n = 100,000 took 21 s instead of 12 s. Not for concurrent use.
class SingleThreadedBlas {
 public:
  SingleThreadedBlas() {
    if (openblas_get_num_threads != nullptr && openblas_set_num_threads != nullptr) {
      previous_ = openblas_get_num_threads();
      if (previous_ > 1) openblas_set_num_threads(1);
    }
  }
  ~SingleThreadedBlas() {
    if (previous_ > 1) openblas_set_num_threads(previous_);
  }
  SingleThreadedBlas(const SingleThreadedBlas&) = delete;
  SingleThreadedBlas& operator=(const SingleThreadedBlas&) = delete;

 private:
  int previous_ = 0;
};

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_SRC_KERNELS_BLAS_H_
