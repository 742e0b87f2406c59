// One round of the flip search on the ranks (rank_passes.h): each rank scores its own rows.
#ifdef LEVGP_HAVE_MUMPS
#include <algorithm>
#include <limits>
#include <vector>

#include "kernels/neighbour_conditional.h"
#include "likelihood/rank_passes/pass_context.h"
#include "likelihood/rank_passes/rank_passes.h"

namespace levgp {
namespace internal {
namespace {

void ScoreMoves(RankRows& rows, const BlockMoveQuery* query, BlockMoves* result) {
  Group& group = TheGroup();
  double numbers[2] = {0.0, 0.0};
  if (group.rank == 0) {
    numbers[0] = query->lambda;
    numbers[1] = query->below;
  }
  MPI_Bcast(numbers, 2, MPI_DOUBLE, 0, group.comm);
  const double lambda = numbers[0], below = numbers[1];
  const int m = rows.outputs_width();
  const double nan = std::numeric_limits<double>::quiet_NaN();
  std::vector<double> gain(rows.own(), nan);
  std::vector<char> passed(rows.own(), 0);
  auto in_s = [&rows](int j) { return rows.leverage()[j] > 0.5; };
  const int threads = ThreadCount(0, 2e4 * rows.own());
#pragma omp parallel num_threads(threads) if (threads > 1)
  {
    NeighbourScratch scratch;
    std::vector<double> mean(std::max(m, 1));
#pragma omp for schedule(dynamic, 64)
    for (int a = 0; a < rows.own(); ++a) {
      const bool s = in_s(a);
      passed[a] = ScoreMoveRow(
          rows.kernel(), rows.dims(), a, &rows.columns()[rows.pointers()[a]],
          &rows.base()[rows.pointers()[a]], rows.pointers()[a + 1] - rows.pointers()[a],
          [&](int j) { return in_s(j) != s; }, [&rows](int j) { return rows.ids()[j]; },
          [&](int j, int o) { return rows.alpha()[static_cast<size_t>(j) * m + o]; }, m,
          [&rows](int j) { return rows.Point(j); }, &rows.outputs()[static_cast<size_t>(a) * m],
          &rows.alpha()[static_cast<size_t>(a) * m], rows.inverse_diagonal()[a],
          s ? lambda : -lambda, mean.data(), &scratch, &gain[a]);
    }
  }
  long long screened = 0, all_screened = 0;
  std::vector<int> samples;
  std::vector<double> gains, coordinates;
  for (int a = 0; a < rows.own(); ++a) {
    screened += passed[a];
    if (passed[a] && gain[a] < below) {
      samples.push_back(rows.ids()[a]);
      gains.push_back(gain[a]);
      coordinates.insert(coordinates.end(),
                         rows.points().begin() + static_cast<size_t>(a) * rows.dims(),
                         rows.points().begin() + static_cast<size_t>(a + 1) * rows.dims());
    }
  }
  MPI_Reduce(&screened, &all_screened, 1, MPI_LONG_LONG, MPI_SUM, 0, group.comm);
  const RootGather gather(group.comm, static_cast<int>(samples.size()));
  const std::vector<int> all_samples = gather.Gather(samples.data(), 1);
  const std::vector<double> all_gains = gather.Gather(gains.data(), 1);
  const std::vector<double> all_coordinates = gather.Gather(coordinates.data(), rows.dims());
  if (group.rank != 0) return;
  std::vector<size_t> order(all_samples.size());
  for (size_t t = 0; t < order.size(); ++t) order[t] = t;
  std::sort(order.begin(), order.end(),
            [&all_samples](size_t p, size_t q) { return all_samples[p] < all_samples[q]; });
  result->samples.resize(order.size());
  result->gains.resize(static_cast<Eigen::Index>(order.size()));
  result->coordinates.resize(static_cast<Eigen::Index>(order.size()), rows.dims());
  for (size_t t = 0; t < order.size(); ++t) {
    result->samples[t] = all_samples[order[t]];
    result->gains[static_cast<Eigen::Index>(t)] = all_gains[order[t]];
    for (int c = 0; c < rows.dims(); ++c)
      result->coordinates(static_cast<Eigen::Index>(t), c) =
          all_coordinates[order[t] * static_cast<size_t>(rows.dims()) + c];
  }
  result->screened = all_screened;
}

const bool kRegistered =
    RegisterRowPass(kBlockMovesPass, [](RankRows& rows) { ScoreMoves(rows, nullptr, nullptr); });

}  // namespace

bool ScoreBlockMovesOnRanks(const DistributedFactorization& ranks, const BlockMoveQuery& query,
                            BlockMoves* result, std::string* error) {
  return ranks.RunRowPass(
      kBlockMovesPass, "ScoreBlockMoves",
      DistributedFactorization::kRowSolution | DistributedFactorization::kRowInverseDiagonal,
      nullptr,
      [&](RankRows& rows, bool) {
        ScoreMoves(rows, &query, result);
        return true;
      },
      error);
}

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_HAVE_MUMPS
