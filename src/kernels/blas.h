// Thin wrappers over the reference BLAS interface (OpenBLAS on Debian) for the n x m products of
// the full-scale approximation: Eigen's own GEMM and TRSM ran them at about a tenth of OpenBLAS's
// speed on this machine (n = 20,000, m = 400). Column-major Eigen matrices only.
#ifndef LEVGP_SRC_KERNELS_BLAS_H_
#define LEVGP_SRC_KERNELS_BLAS_H_

#include <Eigen/Core>
#include <algorithm>

extern "C" {
void dgemm_(const char* transa, const char* transb, const int* m, const int* n, const int* k,
            const double* alpha, const double* a, const int* lda, const double* b, const int* ldb,
            const double* beta, double* c, const int* ldc);
void dtrsm_(const char* side, const char* uplo, const char* transa, const char* diag, const int* m,
            const int* n, const double* alpha, const double* a, const int* lda, double* b,
            const int* ldb);
void dsymm_(const char* side, const char* uplo, const int* m, const int* n, const double* alpha,
            const double* a, const int* lda, const double* b, const int* ldb, const double* beta,
            double* c, const int* ldc);
// OpenBLAS's thread control, weak: another BLAS (reference, BLIS) simply lacks it.
void openblas_set_num_threads(int threads) __attribute__((weak));
int openblas_get_num_threads() __attribute__((weak));
}

namespace levgp {
namespace internal {

/// Column-major blocks addressed by pointer and leading dimension (blocks inside a supernode, or
/// whole Eigen matrices through Ref / ConstRef).
struct BlockRef {
  double* data;
  int rows, cols, ld;
};
struct ConstBlockRef {
  const double* data;
  int rows, cols, ld;
};

inline BlockRef Ref(Eigen::MatrixXd* m) {
  return {m->data(), static_cast<int>(m->rows()), static_cast<int>(m->cols()),
          static_cast<int>(m->rows())};
}
inline ConstBlockRef ConstRef(const Eigen::MatrixXd& m) {
  return {m.data(), static_cast<int>(m.rows()), static_cast<int>(m.cols()),
          static_cast<int>(m.rows())};
}

/// C = beta C + alpha op(A) op(B) on blocks, op = transpose when the flag is set.
inline void GemmBlock(bool transpose_a, bool transpose_b, double alpha, ConstBlockRef A,
                      ConstBlockRef B, double beta, BlockRef C) {
  const int k = transpose_a ? A.rows : A.cols;
  if (C.rows == 0 || C.cols == 0) return;
  const char ta = transpose_a ? 'T' : 'N', tb = transpose_b ? 'T' : 'N';
  const int lda = std::max(1, A.ld), ldb = std::max(1, B.ld), ldc = std::max(1, C.ld);
  dgemm_(&ta, &tb, &C.rows, &C.cols, &k, &alpha, A.data, &lda, B.data, &ldb, &beta, C.data, &ldc);
}

/// C = beta C + alpha A B, A symmetric with its lower triangle stored.
inline void SymmLowerLeft(double alpha, ConstBlockRef A, ConstBlockRef B, double beta, BlockRef C) {
  if (C.rows == 0 || C.cols == 0) return;
  const char side = 'L', uplo = 'L';
  const int lda = std::max(1, A.ld), ldb = std::max(1, B.ld), ldc = std::max(1, C.ld);
  dsymm_(&side, &uplo, &C.rows, &C.cols, &alpha, A.data, &lda, B.data, &ldb, &beta, C.data, &ldc);
}

/// B <- B op(L)^-1 (from the right) or op(L)^-1 B (from the left), L lower triangular, non-unit.
inline void TrsmLowerBlock(bool on_the_right, bool transpose, ConstBlockRef L, BlockRef B) {
  if (B.rows == 0 || B.cols == 0) return;
  const char side = on_the_right ? 'R' : 'L', uplo = 'L', trans = transpose ? 'T' : 'N', diag = 'N';
  const double one = 1.0;
  const int lda = std::max(1, L.ld), ldb = std::max(1, B.ld);
  dtrsm_(&side, &uplo, &trans, &diag, &B.rows, &B.cols, &one, L.data, &lda, B.data, &ldb);
}

/// C = beta C + alpha op(A) op(B), op = transpose when the flag is set. C must have the shape.
inline void Gemm(bool transpose_a, bool transpose_b, double alpha, const Eigen::MatrixXd& A,
                 const Eigen::MatrixXd& B, double beta, Eigen::MatrixXd* C) {
  GemmBlock(transpose_a, transpose_b, alpha, ConstRef(A), ConstRef(B), beta, Ref(C));
}

/// B <- B op(L)^-1 (solve X op(L) = B from the right), L lower triangular, non-unit.
inline void SolveLowerOnTheRight(const Eigen::MatrixXd& L, bool transpose, Eigen::MatrixXd* B) {
  TrsmLowerBlock(/*on_the_right=*/true, transpose, ConstRef(L), Ref(B));
}

/// B <- L^-1 B (from the left), L lower triangular, non-unit.
inline void SolveLowerOnTheLeft(const Eigen::MatrixXd& L, Eigen::MatrixXd* B) {
  TrsmLowerBlock(/*on_the_right=*/false, /*transpose=*/false, ConstRef(L), Ref(B));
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
