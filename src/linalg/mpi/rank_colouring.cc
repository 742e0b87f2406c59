#include "linalg/mpi/rank_colouring.h"

#include <Eigen/Core>
#include <algorithm>
#include <limits>
#include <unordered_map>

#include "kernels/morton_order.h"
#include "levgp/kernels/neighbour_search.h"
#include "linalg/mpi/exchange.h"
#include "linalg/probe_signs.h"

namespace levgp {
namespace internal {
namespace {

// The smallest colour none of `neighbours` has (colour < 0: not coloured yet). `seen` is scratch
// space that grows with the colours; `stamp` must differ from every earlier call's.
int SmallestFreeColour(const std::vector<int>& neighbour_colours, int stamp,
                       std::vector<int>* seen) {
  for (int c : neighbour_colours) {
    if (c < 0) continue;
    if (c >= static_cast<int>(seen->size())) seen->resize(c + 1, -1);
    (*seen)[c] = stamp;
  }
  int c = 0;
  while (c < static_cast<int>(seen->size()) && (*seen)[c] == stamp) ++c;
  return c;
}

}  // namespace

std::vector<int> ColourAcrossRanks(MPI_Comm comm, const Kernel& kernel, int dims,
                                   const RankPoints& own, double distance, int* colours) {
  const int n_own = own.size();
  std::vector<std::vector<int>> offered;  // where each point's colour must go
  const RankPoints halo = FindHalo(comm, kernel, dims, own, distance, &offered);
  const Eigen::MatrixXd scaled = ScaledPoints(own, dims, kernel);
  const Eigen::MatrixXd halo_scaled = ScaledPoints(halo, dims, kernel);
  std::vector<int> colour(n_own + halo.size(), -1);  // own points, then the halo's
  // The points near another rank: within the distance of a halo point.
  std::vector<int> boundary;
  std::vector<char> is_boundary(n_own, 0);
  if (n_own > 0 && halo.size() > 0) {
    const RadiusSearch search(scaled);
    for (int begin = 0; begin < halo.size(); begin += kSearchChunk) {
      const int count = std::min(kSearchChunk, halo.size() - begin);
      const SparseMatrix near_halo = search.Cross(halo_scaled.middleRows(begin, count), distance);
      for (Eigen::Index k = 0; k < near_halo.nonZeros(); ++k)
        is_boundary[near_halo.innerIndexPtr()[k]] = 1;
    }
    for (int a = 0; a < n_own; ++a)
      if (is_boundary[a]) boundary.push_back(a);
  }
  // Their neighbours among the own and halo points (halo point h is n_own + h), itself left out:
  // a thin strip's lists, not every point's.
  std::vector<std::vector<int>> near(boundary.size());
  if (!boundary.empty()) {
    Eigen::MatrixXd everything(n_own + halo.size(), dims), queries;
    everything.topRows(n_own) = scaled;
    everything.bottomRows(halo.size()) = halo_scaled;
    const RadiusSearch search(everything);
    const int total = static_cast<int>(boundary.size());
    for (int begin = 0; begin < total; begin += kSearchChunk) {
      const int count = std::min(kSearchChunk, total - begin);
      queries.resize(count, dims);
      for (int q = 0; q < count; ++q) queries.row(q) = scaled.row(boundary[begin + q]);
      const SparseMatrix pattern = search.Cross(queries, distance);
      for (int q = 0; q < count; ++q) {
        std::vector<int>& list = near[begin + q];
        for (SparseMatrix::InnerIterator it(pattern, q); it; ++it)
          if (it.row() != boundary[begin + q]) list.push_back(static_cast<int>(it.row()));
      }
    }
  }
  std::unordered_map<int, int> halo_slot;
  for (int h = 0; h < halo.size(); ++h) halo_slot.emplace(halo.ids[h], n_own + h);
  auto priority = [&](int slot) {
    const int id = slot < n_own ? own.ids[slot] : halo.ids[slot - n_own];
    return std::make_pair(MixBits(static_cast<std::uint64_t>(id)), id);
  };
  std::vector<int> seen, neighbour_colours;
  int stamp = 0;
  // Jones-Plassmann rounds over the points near another rank. Two points that colour in the same
  // round are never neighbours (one outranks the other), and a point sees the halo's colours of
  // the rounds before, so the colours agree across the ranks. The other points take no part (the
  // halo's are near their own ranks' boundaries): they are coloured afterwards, around these.
  while (true) {
    int uncoloured = 0;
    std::vector<int> destination, news;
    for (size_t b = 0; b < boundary.size(); ++b) {
      const int a = boundary[b];
      if (colour[a] >= 0) continue;
      bool highest = true;
      for (int j : near[b]) {
        const bool taking_part = j >= n_own || is_boundary[j];
        if (taking_part && colour[j] < 0 && priority(j) > priority(a)) {
          highest = false;
          break;
        }
      }
      if (!highest) {
        ++uncoloured;
        continue;
      }
      neighbour_colours.clear();
      for (int j : near[b]) neighbour_colours.push_back(colour[j]);
      colour[a] = SmallestFreeColour(neighbour_colours, ++stamp, &seen);
      for (int r : offered[a]) {
        destination.push_back(r);
        news.insert(news.end(), {own.ids[a], colour[a]});
      }
    }
    const std::vector<int> heard = ExchangeItems(comm, destination, news, 2);
    for (size_t t = 0; t < heard.size(); t += 2) {
      const auto found = halo_slot.find(heard[t]);
      if (found != halo_slot.end()) colour[found->second] = heard[t + 1];
    }
    int left = 0;
    MPI_Allreduce(&uncoloured, &left, 1, MPI_INT, MPI_SUM, comm);
    if (left == 0) break;
  }
  // The rest greedily in Morton order over the bounding box of all the ranks' points, in batches
  // of searches as ColourByDistance does (their neighbours are this rank's points alone).
  std::vector<double> box(2 * static_cast<size_t>(dims), -std::numeric_limits<double>::infinity());
  for (int a = 0; a < n_own; ++a) {
    for (int c = 0; c < dims; ++c) {
      box[c] = std::max(box[c], -scaled(a, c));
      box[dims + c] = std::max(box[dims + c], scaled(a, c));
    }
  }
  MPI_Allreduce(MPI_IN_PLACE, box.data(), 2 * dims, MPI_DOUBLE, MPI_MAX, comm);
  Eigen::RowVectorXd low(dims), span(dims);
  for (int c = 0; c < dims; ++c) {
    low[c] = -box[c];
    span[c] = box[dims + c] - low[c];
  }
  std::vector<int> order;
  for (int a : MortonOrder(scaled, low, span))
    if (!is_boundary[a]) order.push_back(a);
  if (!order.empty()) {
    const RadiusSearch search(scaled);
    Eigen::MatrixXd queries;
    for (size_t begin = 0; begin < order.size(); begin += kSearchChunk) {
      const int count = static_cast<int>(std::min<size_t>(kSearchChunk, order.size() - begin));
      queries.resize(count, dims);
      for (int q = 0; q < count; ++q) queries.row(q) = scaled.row(order[begin + q]);
      const SparseMatrix pattern = search.Cross(queries, distance);
      for (int q = 0; q < count; ++q) {
        neighbour_colours.clear();
        for (SparseMatrix::InnerIterator it(pattern, q); it; ++it)
          neighbour_colours.push_back(colour[it.row()]);
        colour[order[begin + q]] = SmallestFreeColour(neighbour_colours, ++stamp, &seen);
      }
    }
  }
  int largest = -1;
  for (int a = 0; a < n_own; ++a) largest = std::max(largest, colour[a]);
  MPI_Allreduce(MPI_IN_PLACE, &largest, 1, MPI_INT, MPI_MAX, comm);
  *colours = largest + 1;
  colour.resize(n_own);
  return colour;
}

}  // namespace internal
}  // namespace levgp
