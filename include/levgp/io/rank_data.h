// A CSV data set read on the ranks of the MpiSession (mpi_session.h): rank r of R parses part r of
// the file (csv_parts.h) and keeps the chosen columns of its rows as its block
// (linalg/rank_samples.h). No rank reads or holds the whole file, so a data set larger than one
// machine's memory can be fitted by many (docs/scale_out.md). On a single process the one part is
// the whole file.
#ifndef LEVGP_IO_RANK_DATA_H_
#define LEVGP_IO_RANK_DATA_H_

#include <Eigen/Core>
#include <string>
#include <vector>

#include "levgp/export.h"
#include "levgp/linalg/rank_samples.h"

namespace levgp {

/// Which file and columns ReadCsvOnRanks reads.
struct LEVGP_EXPORT RankDataRequest {
  std::string path;
  std::vector<std::string> inputs;   ///< column names, in the order wanted
  std::vector<std::string> outputs;  ///< column names, in the order wanted
  std::string leverage;              ///< a column of leverages in [-1, 1], or empty
};

/// Rank 0 (the workers follow inside ServeWorkers): reads the request on every rank and returns
/// the data set's handle and sizes. False, with nothing kept on any rank, for the errors ReadCsv
/// and SelectColumns report, with their messages (FILE:LINE:COLUMN), and for a leverage outside
/// [-1, 1] ("FILE:LINE:COLUMN: leverage 1.5 in column 'g' is outside [-1, 1]").
LEVGP_EXPORT bool ReadCsvOnRanks(const RankDataRequest& request, RankSamples* samples,
                                 std::string* error);

/// Rank 0: the leverage column of samples read with one (n values, in file order; all ones when
/// the request named none). The one per-sample column an evaluation at given leverages needs here.
LEVGP_EXPORT Eigen::VectorXd GatherLeverage(const RankSamples& samples);

}  // namespace levgp

#endif  // LEVGP_IO_RANK_DATA_H_
