// Samples that live on the ranks: each rank of the MpiSession holds one block of consecutive rows
// of a data set (its part of the file, io/rank_data.h), and no rank holds them all. MUMPS's
// analysis takes its points from the blocks (DistributedFactorization::AnalyseKernelOnRanks) and
// its outputs travel with them, so that rank 0 drives a likelihood over data it never sees
// (MarginalLikelihood's RankSamples constructor).
#ifndef LEVGP_LINALG_RANK_SAMPLES_H_
#define LEVGP_LINALG_RANK_SAMPLES_H_

#include <Eigen/Core>
#include <vector>

#include "levgp/export.h"

namespace levgp {

/// One rank's block: rows [first_row, first_row + rows()) of the data set, in file order.
struct LEVGP_EXPORT RankBlock {
  long long first_row = 0;
  int dims = 0;
  int outputs = 0;
  std::vector<double> inputs;    ///< rows x dims, row-major
  std::vector<double> values;    ///< rows x outputs, row-major
  std::vector<double> leverage;  ///< one per row, or empty
  int rows() const { return dims > 0 ? static_cast<int>(inputs.size() / dims) : 0; }
};

/// What rank 0 knows of a data set on the ranks: its handle and sizes, not its rows.
struct LEVGP_EXPORT RankSamples {
  int handle = 0;  ///< 0: none
  long long n = 0;
  int dims = 0;
  int outputs = 0;
  bool has_leverage = false;
};

/// Every rank, collectively (inside a rank task): keeps this rank's block under a new handle, the
/// same on every rank, and returns it.
LEVGP_EXPORT int StoreRankBlock(RankBlock block);
/// This rank's block of `handle`, or nullptr.
LEVGP_EXPORT const RankBlock* FindRankBlock(int handle);
/// Rank 0: frees the blocks of `handle` on every rank.
LEVGP_EXPORT void DropRankSamples(int handle);

/// Rank 0: per output, the k-th smallest (from 0) of its n values, exactly (k = n / 2 is the
/// median LeveragedGP centres on); no rank sees another's values.
LEVGP_EXPORT std::vector<double> OutputOrderStatistics(const RankSamples& samples, long long k);
/// The same of y - offset per output, or of |y - offset - centre| when `centre` is given (the
/// absolute deviations a MAD takes the median of); each one value per output, or empty for 0.
LEVGP_EXPORT std::vector<double> OutputOrderStatistics(const RankSamples& samples, long long k,
                                                       const std::vector<double>& offset,
                                                       const std::vector<double>& centre);
/// Rank 0: the pooled variance of the outputs minus `offset` (one per output), as the flip
/// search's noise schedule and the hyperparameter fit's initial kernel and bounds use it: the
/// squared deviations from each output's mean over (n - 1) m; 1 when n < 2 or it is not a
/// positive number. The sums go over the ranks, so it equals the one-process value to rounding,
/// not bit for bit.
LEVGP_EXPORT double OutputVariance(const RankSamples& samples, const Eigen::RowVectorXd& offset);
/// The same pooled variance of outputs held here (rows are samples).
LEVGP_EXPORT double OutputVariance(const Eigen::MatrixXd& outputs);
/// Rank 0: per output, the sum over the samples of (y - offset - mean)^2, the mean over all
/// samples (OutputVariance's sums before pooling).
LEVGP_EXPORT std::vector<double> OutputSquaredDeviations(const RankSamples& samples,
                                                         const Eigen::RowVectorXd& offset);

/// Rank 0: the file rows `rows` (increasing, distinct, each in [0, n)) of the samples, gathered
/// from the ranks that hold them: their inputs (rows x dims) and outputs as read (rows x outputs).
/// For the few rows a subsample or a sampled estimate reads, never for all.
LEVGP_EXPORT void GatherRankRows(const RankSamples& samples, const std::vector<long long>& rows,
                                 Eigen::MatrixXd* inputs, Eigen::MatrixXd* outputs);
/// Rank 0: each input's smallest and largest value over all samples.
LEVGP_EXPORT void InputBounds(const RankSamples& samples, Eigen::RowVectorXd* lower,
                              Eigen::RowVectorXd* upper);
/// Rank 0: per row of `queries` (inputs as given; divided by `scales` like the samples), how
/// many samples lie closer than `radius` in the scaled coordinates: RadiusSearch::Cross's count
/// over all samples. Every rank scans its own block.
LEVGP_EXPORT std::vector<long long> CountWithin(const RankSamples& samples,
                                                const Eigen::MatrixXd& queries,
                                                const std::vector<double>& scales, double radius);
/// Rank 0: the k samples nearest to `point` in the inputs divided by `scales` (empty: 1; the
/// coordinates ScaledInputs makes), sample `exclude` left out (-1: none), nearest first with ties
/// to the lower row: RadiusSearch::Nearest's order over all samples. Each rank sends its own k
/// nearest, so rank 0 receives k per rank.
LEVGP_EXPORT std::vector<long long> NearestSamples(const RankSamples& samples,
                                                   const Eigen::RowVectorXd& point,
                                                   const std::vector<double>& scales, int k,
                                                   long long exclude);

}  // namespace levgp

#endif  // LEVGP_LINALG_RANK_SAMPLES_H_
