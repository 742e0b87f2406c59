// diag(K^-1) by probing: solves with one probe column per colour class, where samples of one
// colour lie farther apart than a distance beyond which K^-1 has decayed (Tang and Saad's probing,
// with random signs inside each class so that the estimate is unbiased).
//
// Why: the robust start and the binary flip search need the leave-one-out variances 1 / (K^-1)_kk
// of every sample in every round. CHOLMOD gives them exactly from its factor (Takahashi), but
// MUMPS hides its factor, and its entries of the inverse (ICNTL(30)) cost n sparse solves: 4.6 s
// at 30,000 samples where CHOLMOD takes 0.5 s, growing as n^2. Probing costs one solve per colour
// (a few hundred columns in 2-D, in blocks), independent of n per colour.
//
// For sample k of colour c, the probe z_c = sum over samples j of colour c of s_j e_j (s_j = +-1)
// gives s_k (K^-1 z_c)_k = (K^-1)_kk + sum_{j != k, colour c} s_k s_j (K^-1)_kj: exact up to the
// entries of K^-1 between samples at least `distance` apart, with zero mean over the signs.
#ifndef LEVGP_LIKELIHOOD_PROBED_DIAGONAL_H_
#define LEVGP_LIKELIHOOD_PROBED_DIAGONAL_H_

#include <Eigen/Core>
#include <cstdint>
#include <functional>
#include <vector>

#include "levgp/export.h"
#include "levgp/linalg/factorization.h"

namespace levgp {

/// Colour classes of the rows of a point set: colour[i] in [0, colours).
struct LEVGP_EXPORT DistanceColouring {
  std::vector<int> colour;
  int colours = 0;
};

/// A greedy colouring of the rows of `points` (n x d, Euclidean) in which two rows closer than
/// `distance` never share a colour. Deterministic: rows are coloured in the Z-order of their
/// coordinates (fewer colours than in a random row order), with k-d tree radius searches in
/// batches, O(n (log n + ball)), once per radius.
LEVGP_EXPORT DistanceColouring ColourByDistance(const Eigen::MatrixXd& points, double distance,
                                                int threads = 0);

/// Options of ProbedInverseDiagonal.
struct LEVGP_EXPORT ProbingOptions {
  /// Probe columns per solve: memory n x block doubles (512 MB at 10^6 samples and 64).
  int block = 64;
  /// Seed of the signs inside each colour class.
  std::uint64_t seed = 1;
};

/// diag(K^-1) estimated from `factorization` (of K) with one probe per colour of `colouring`.
/// Empty when `should_stop` (if set) asks to stop between blocks.
LEVGP_EXPORT Eigen::VectorXd ProbedInverseDiagonal(const Factorization& factorization,
                                                   const DistanceColouring& colouring,
                                                   const ProbingOptions& options = ProbingOptions(),
                                                   const std::function<bool()>& should_stop = {});

/// The same estimate left where the factorisation's rows live
/// (DistributedFactorization::ProbeDiagonalOnRows, floored at 1 / K_ii), for the flip round that
/// reads it there. False with *error when the factorisation cannot, or should_stop stopped it.
LEVGP_EXPORT bool ProbedInverseDiagonalOnRows(Factorization* factorization,
                                              const DistanceColouring& colouring,
                                              const ProbingOptions& options,
                                              const std::function<bool()>& should_stop,
                                              std::string* error);

}  // namespace levgp

#endif  // LEVGP_LIKELIHOOD_PROBED_DIAGONAL_H_
