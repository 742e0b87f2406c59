// NeighbourMedianQuery on the ranks (rank_passes.h): the robust start's local spread over samples
// that live there.
#ifdef LEVGP_HAVE_MUMPS
#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <vector>

#include "kernels/neighbour_median.h"
#include "levgp/kernels/neighbour_search.h"
#include "likelihood/rank_passes/pass_context.h"
#include "likelihood/rank_passes/rank_passes.h"

namespace levgp {
namespace internal {
namespace {

void NeighbourMedians(RankRows& rows, const NeighbourMedianQuery* query, Eigen::VectorXd* medians) {
  Group& group = TheGroup();
  int k = group.rank == 0 ? query->k : 0;
  MPI_Bcast(&k, 1, MPI_INT, 0, group.comm);
  const std::vector<double> in = rows.ScatterPointValues(
      [query](int id, double* out) {
        out[0] = query->values[id];
        out[1] = query->flags[id];
      },
      2);
  const int d = rows.dims();
  const int wanted = static_cast<int>(std::min<long long>(k, static_cast<long long>(rows.n()) - 1));
  Eigen::MatrixXd own(rows.own(), d);
  std::vector<double> box(2 * static_cast<size_t>(d));
  for (int c = 0; c < d; ++c) {
    box[c] = std::numeric_limits<double>::infinity();
    box[d + c] = -std::numeric_limits<double>::infinity();
  }
  for (int a = 0; a < rows.own(); ++a)
    for (int c = 0; c < d; ++c) {
      own(a, c) = rows.Point(a)[c];
      box[c] = std::min(box[c], own(a, c));
      box[d + c] = std::max(box[d + c], own(a, c));
    }
  std::vector<double> boxes(box.size() * group.size);
  MPI_Allgather(box.data(), 2 * d, MPI_DOUBLE, boxes.data(), 2 * d, MPI_DOUBLE, group.comm);
  const std::unique_ptr<RadiusSearch> search =
      rows.own() > 0 ? std::make_unique<RadiusSearch>(own) : nullptr;
  auto squared = [d](const double* a, const double* b) {
    double sum = 0.0;
    for (int c = 0; c < d; ++c) sum += (a[c] - b[c]) * (a[c] - b[c]);
    return sum;
  };
  struct Candidate {
    double distance;
    int id;
    double value, flag;
    bool operator<(const Candidate& other) const {
      return distance < other.distance || (distance == other.distance && id < other.id);
    }
  };
  // This rank's points within squared distance `bound` of `point` (`self`: an own point to
  // leave out, or -1).
  auto within = [&](const double* point, double bound, int self, std::vector<Candidate>* found) {
    if (rows.own() == 0) return;
    const Eigen::Map<const Eigen::RowVectorXd> row(point, d);
    const double radius = std::isinf(bound) ? bound : std::sqrt(bound) * (1.0 + 1e-9) + 1e-300;
    const SparseMatrix near = search->Cross(Eigen::MatrixXd(row), radius, 1);
    for (SparseMatrix::InnerIterator it(near, 0); it; ++it) {
      const int b = static_cast<int>(it.row());
      const double distance = squared(point, rows.Point(b));
      if (b != self && distance <= bound)
        found->push_back({distance, rows.ids()[b], in[2 * static_cast<size_t>(b)],
                          in[2 * static_cast<size_t>(b) + 1]});
    }
  };
  constexpr int kBlock = 1 << 14;
  int blocks = (rows.own() + kBlock - 1) / kBlock;
  MPI_Allreduce(MPI_IN_PLACE, &blocks, 1, MPI_INT, MPI_MAX, group.comm);
  std::vector<double> out(static_cast<size_t>(rows.own()),
                          std::numeric_limits<double>::quiet_NaN());
  const int local_k = std::max(0, std::min(wanted, rows.own() - 1));
  const int threads = ThreadCount(0, 2e4 * rows.own());
  for (int block = 0; block < blocks; ++block) {
    const int begin = std::min(rows.own(), block * kBlock);
    const int count = std::min(kBlock, rows.own() - begin);
    std::vector<std::vector<Candidate>> found(count);
    std::vector<double> bound(count, std::numeric_limits<double>::infinity());
    const Eigen::MatrixXi nearest = count > 0 && local_k > 0
                                        ? search->Nearest(begin, count, local_k, threads)
                                        : Eigen::MatrixXi(count, 0);
#pragma omp parallel for schedule(dynamic, 64) num_threads(threads) if (threads > 1)
    for (int r = 0; r < count; ++r) {
      const int a = begin + r;
      if (local_k == wanted && wanted > 0)
        bound[r] = squared(rows.Point(a), rows.Point(nearest(r, local_k - 1)));
      within(rows.Point(a), bound[r], a, &found[r]);
    }
    // The ranks whose boxes lie within a point's bound answer for it.
    std::vector<int> destination;
    std::vector<double> asked;
    for (int r = 0; r < count; ++r) {
      const double* point = rows.Point(begin + r);
      for (int s = 0; s < group.size; ++s) {
        if (s == group.rank) continue;
        const double* lower = &boxes[static_cast<size_t>(s) * 2 * d];
        double gap = 0.0;
        for (int c = 0; c < d; ++c) {
          const double outside = std::max({0.0, lower[c] - point[c], point[c] - lower[d + c]});
          gap += outside * outside;
        }
        if (!(gap <= bound[r])) continue;  // also an empty rank's box
        destination.push_back(s);
        asked.push_back(r);
        asked.push_back(bound[r]);
        asked.insert(asked.end(), point, point + d);
      }
    }
    std::vector<int> from;
    const std::vector<double> queries = SendToRanks(destination, asked, 2 + d, &from);
    destination.clear();
    std::vector<double> answers;
    std::vector<Candidate> near;
    size_t at = 0;
    for (int s = 0; s < group.size; ++s) {
      for (int q = 0; q < from[s]; ++q, at += 2 + d) {
        near.clear();
        within(&queries[at + 2], queries[at + 1], -1, &near);
        const size_t keep = std::min(near.size(), static_cast<size_t>(wanted));
        std::partial_sort(near.begin(), near.begin() + keep, near.end());
        for (size_t c = 0; c < keep; ++c) {
          destination.push_back(s);
          answers.insert(answers.end(),
                         {queries[at], near[c].distance, static_cast<double>(near[c].id),
                          near[c].value, near[c].flag});
        }
      }
    }
    const std::vector<double> replies = SendToRanks(destination, answers, 5);
    for (size_t t = 0; t + 5 <= replies.size(); t += 5)
      found[static_cast<size_t>(replies[t])].push_back(
          {replies[t + 1], static_cast<int>(replies[t + 2]), replies[t + 3], replies[t + 4]});
#pragma omp parallel for schedule(dynamic, 64) num_threads(threads) if (threads > 1)
    for (int r = 0; r < count; ++r) {
      std::vector<Candidate>& candidates = found[r];
      const size_t keep = std::min(candidates.size(), static_cast<size_t>(wanted));
      std::partial_sort(candidates.begin(), candidates.begin() + keep, candidates.end());
      std::vector<double> scratch;
      out[begin + r] = FlaggedNeighbourMedian(
          static_cast<int>(keep), [&](int p) { return candidates[p].flag > 0.5; },
          [&](int p) { return candidates[p].value; }, &scratch);
    }
  }
  if (group.rank == 0) medians->resize(rows.n());
  rows.GatherOwnRows(out.data(), 1, [&](int id, const double* row) { (*medians)[id] = *row; });
}

const bool kRegistered = RegisterRowPass(
    kNeighbourMediansPass, [](RankRows& rows) { NeighbourMedians(rows, nullptr, nullptr); });

}  // namespace

bool NeighbourMediansOnRanks(const DistributedFactorization& ranks,
                             const NeighbourMedianQuery& query, Eigen::VectorXd* medians,
                             std::string* error) {
  const Eigen::Index n = ranks.num_rows();
  if (query.values.size() != n || static_cast<Eigen::Index>(query.flags.size()) != n ||
      query.k < 0) {
    if (error) *error = "NeighbourMedians: one value and flag per sample is needed";
    return false;
  }
  return ranks.RunRowPass(
      kNeighbourMediansPass, "NeighbourMedians", 0u, nullptr,
      [&](RankRows& rows, bool) {
        NeighbourMedians(rows, &query, medians);
        return true;
      },
      error);
}

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_HAVE_MUMPS
