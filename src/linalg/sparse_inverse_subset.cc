#include "levgp/linalg/sparse_inverse_subset.h"

#include <stdexcept>
#include <string>
#include <vector>

namespace levgp {

// Takahashi, Fagan & Chin (1973). Columns are done from last to first; column j needs Z(S_j, S_j),
// where S_j is the row set of L below the diagonal. Every such Z_ik (i > k) lies in column k of the
// pattern because the pattern of a Cholesky factor is closed under the elimination tree, and column
// k > j is already final. Column j is scattered into a position map once, then each k in S_j walks
// column k of Z and picks out the rows that are also in S_j: every Z_ik (i > k, both in S_j) feeds
// both z_i (with L_kj) and, by symmetry, z_k (with L_ij). Cost O(sum_j sum_{k in S_j} |S_k|).
SparseMatrix TakahashiInverseSubset(const SparseMatrix& unit_lower,
                                    const Eigen::VectorXd& diagonal) {
  if (unit_lower.rows() != unit_lower.cols() || diagonal.size() != unit_lower.cols()) {
    throw std::invalid_argument("TakahashiInverseSubset: L must be square and match the diagonal");
  }
  SparseMatrix inverse = unit_lower;  // Same index arrays; the values are overwritten.
  inverse.makeCompressed();
  const int n = static_cast<int>(inverse.cols());
  const int* outer = inverse.outerIndexPtr();
  const int* inner = inverse.innerIndexPtr();
  double* z_values = inverse.valuePtr();
  // L's values, read through the (compressed) copy's index arrays.
  std::vector<double> l_values(z_values, z_values + inverse.nonZeros());

  std::vector<int> position(n, -1);  // Row -> offset within S_j, -1 when not in S_j.
  std::vector<double> z;             // z_i = Z_ij for i in S_j, accumulated.
  for (int j = n - 1; j >= 0; --j) {
    const int start = outer[j];
    const int end = outer[j + 1];
    if (start == end || inner[start] != j) {
      throw std::invalid_argument("TakahashiInverseSubset: column " + std::to_string(j) +
                                  " does not store its diagonal first");
    }
    if (!(diagonal[j] > 0.0)) {
      throw std::invalid_argument("TakahashiInverseSubset: D_" + std::to_string(j) +
                                  " is not positive");
    }
    const int size = end - start - 1;  // |S_j|
    const int* rows = inner + start + 1;
    const double* l_column = l_values.data() + start + 1;
    for (int a = 0; a < size; ++a) {
      if (rows[a] <= j || (a > 0 && rows[a] <= rows[a - 1])) {
        throw std::invalid_argument("TakahashiInverseSubset: rows of column " + std::to_string(j) +
                                    " are not sorted and below the diagonal");
      }
      position[rows[a]] = a;
    }
    z.assign(size, 0.0);
    for (int a = 0; a < size; ++a) {
      const int k = rows[a];
      const double l_kj = l_column[a];
      const int k_start = outer[k];
      z[a] -= l_kj * z_values[k_start];  // Z_kk
      int matched = 0;
      for (int p = k_start + 1; p < outer[k + 1]; ++p) {
        const int b = position[inner[p]];
        if (b < 0) continue;
        const double z_ik = z_values[p];
        z[b] -= l_kj * z_ik;
        z[a] -= l_column[b] * z_ik;
        ++matched;
      }
      // Every row of S_j after k must have been found in column k.
      if (matched != size - 1 - a) {
        throw std::invalid_argument(
            "TakahashiInverseSubset: pattern is not closed under the elimination tree (column " +
            std::to_string(k) + " misses rows of column " + std::to_string(j) + ")");
      }
    }
    double z_jj = 1.0 / diagonal[j];
    for (int a = 0; a < size; ++a) {
      z_jj -= l_column[a] * z[a];
      z_values[start + 1 + a] = z[a];
      position[rows[a]] = -1;
    }
    z_values[start] = z_jj;
  }
  return inverse;
}

}  // namespace levgp
