#include "linalg/rank_colouring.h"

#include <Eigen/Core>
#include <algorithm>
#include <limits>
#include <unordered_map>

#include "kernels/morton_order.h"
#include "levgp/kernels/neighbor_search.h"
#include "linalg/mpi_exchange.h"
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
  const RankPoints halo = FindHalo(comm, kernel, dims, own, distance);
  const std::vector<std::vector<int>> offered = OfferedRanks(comm, kernel, dims, own, distance);
  const Eigen::MatrixXd scaled = ScaledPoints(own, dims, kernel);
  // Every own point's neighbours within the distance, own points (index < n_own) and halo points
  // (n_own + their index), itself left out.
  Eigen::MatrixXd everything(n_own + halo.size(), dims);
  everything.topRows(n_own) = scaled;
  if (halo.size() > 0) everything.bottomRows(halo.size()) = ScaledPoints(halo, dims, kernel);
  std::vector<std::vector<int>> near(n_own);
  if (n_own > 0) {
    const SparseMatrix pattern = RadiusSearch(everything).Cross(scaled, distance);
    for (int a = 0; a < n_own; ++a) {
      for (SparseMatrix::InnerIterator it(pattern, a); it; ++it)
        if (it.row() != a) near[a].push_back(static_cast<int>(it.row()));
    }
  }
  std::vector<int> colour(n_own + halo.size(), -1);
  std::vector<char> boundary(n_own, 0);
  for (int a = 0; a < n_own; ++a)
    for (int j : near[a]) boundary[a] |= j >= n_own ? 1 : 0;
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
  // the rounds before, so the colours agree across the ranks.
  while (true) {
    int uncoloured = 0;
    std::vector<int> destination, news;
    for (int a = 0; a < n_own; ++a) {
      if (!boundary[a] || colour[a] >= 0) continue;
      // Only the points near another rank take part (the halo's are near this one); the others
      // are coloured afterwards, around these.
      bool highest = true;
      for (int j : near[a]) {
        const bool taking_part = j >= n_own || boundary[j];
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
      for (int j : near[a]) neighbour_colours.push_back(colour[j]);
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
  // The rest greedily in Morton order over the bounding box of all the ranks' points.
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
  for (int a : MortonOrder(scaled, low, span)) {
    if (colour[a] >= 0) continue;
    neighbour_colours.clear();
    for (int j : near[a]) neighbour_colours.push_back(colour[j]);
    colour[a] = SmallestFreeColour(neighbour_colours, ++stamp, &seen);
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
