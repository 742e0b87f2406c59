#include "linalg/mpi/rank_rows.h"

#include <algorithm>
#include <cstdio>
#include <numeric>
#include <utility>

#include "levgp/kernels/neighbour_search.h"
#include "levgp/linalg/rank_samples.h"

namespace levgp {
namespace internal {

void RankRows::Distribute(const Kernel* kernel, const Eigen::MatrixXd* points, int samples) {
  Group& group = TheGroup();
  const RankBlock* block = samples != 0 ? FindRankBlock(samples) : nullptr;
  if (samples != 0 && block == nullptr) {
    // Cannot happen while every rank runs the same program; stop rather than desynchronise.
    std::fprintf(stderr, "levgp: error: rank %d holds no samples %d\n", group.rank, samples);
    MPI_Abort(MPI_COMM_WORLD, 1);
  }
  int sizes[2] = {0, 0};
  if (block != nullptr) {
    sizes[0] = block->rows();
    sizes[1] = block->dims;
    MPI_Allreduce(MPI_IN_PLACE, &sizes[0], 1, MPI_INT, MPI_SUM, group.comm);
  } else if (group.rank == 0) {
    sizes[0] = static_cast<int>(points->rows());
    sizes[1] = static_cast<int>(points->cols());
  }
  if (block == nullptr) MPI_Bcast(sizes, 2, MPI_INT, 0, group.comm);
  n_ = sizes[0];
  dims_ = sizes[1];
  ReceiveKernel(kernel, true);
  RankPoints own;
  if (block != nullptr) {
    own.ids.resize(block->rows());
    std::iota(own.ids.begin(), own.ids.end(), static_cast<int>(block->first_row));
    own.coordinates = block->inputs;
    own.values = block->values;
    own.width = block->outputs;
  } else {
    own = ScatterRowBlocks(points);
  }
  CutSpace(group.comm, kernel_, dims_, &own);
  block_outputs_ = std::move(own.values);
  block_width_ = own.width;
  const RankPoints halo = FindHalo(group.comm, kernel_, dims_, own, kernel_.support_radius());
  own_ = own.size();
  ids_ = std::move(own.ids);
  ids_.insert(ids_.end(), halo.ids.begin(), halo.ids.end());
  local_points_ = std::move(own.coordinates);
  local_points_.insert(local_points_.end(), halo.coordinates.begin(), halo.coordinates.end());
  GatherPointIds();
  FindNeighbours();
  base_.assign(columns_.size(), 0.0);
  ComputeBase();
  BuildDirectory();
  PlanHaloExchange();
  m_ = 0;
  outputs_.clear();
  alpha_.clear();
  inverse_diagonal_.clear();
}

void RankRows::AssembleLower(const Kernel* kernel, Modulation modulation,
                             const Eigen::VectorXd* leverage, double added, bool kernel_changed,
                             std::vector<double>* values) {
  Group& group = TheGroup();
  const double noise = ShareKernel(kernel, kernel_changed);
  int kind = static_cast<int>(modulation);
  double jitter = added;
  MPI_Bcast(&kind, 1, MPI_INT, 0, group.comm);
  MPI_Bcast(&jitter, 1, MPI_DOUBLE, 0, group.comm);
  const std::vector<double> received =
      ScatterPointValues([leverage](int id, double* out) { *out = (*leverage)[id]; }, 1);
  local_leverage_ = Eigen::Map<const Eigen::VectorXd>(received.data(),
                                                      static_cast<Eigen::Index>(received.size()));
  modulation_ = static_cast<Modulation>(kind);
  const ModulationTable table(modulation_, local_leverage_);
  diagonal_.assign(own_, 0.0);
  size_t slot = 0;
  ForEachLowerEntry([&](int a, int e) {
    double& value = (*values)[slot++];
    value = table.Value(a, columns_[e]) * base_[e];
    if (columns_[e] == a) {
      value += noise;
      diagonal_[a] = value;
      if (jitter != 0.0) value += jitter;
    }
  });
}

RankPoints RankRows::ScatterRowBlocks(const Eigen::MatrixXd* points) const {
  Group& group = TheGroup();
  std::vector<int> counts, offsets;
  std::vector<double> send;
  RowBlocks(n_, dims_, &counts, &offsets);
  if (group.rank == 0) {
    send.resize(static_cast<size_t>(n_) * dims_);
    for (int i = 0; i < n_; ++i)
      for (int c = 0; c < dims_; ++c) send[static_cast<size_t>(i) * dims_ + c] = (*points)(i, c);
  }
  internal::RankPoints block;
  const int begin = RowBegin(n_, group.rank);
  block.ids.resize(RowBegin(n_, group.rank + 1) - begin);
  std::iota(block.ids.begin(), block.ids.end(), begin);
  block.coordinates.resize(block.ids.size() * static_cast<size_t>(dims_));
  MPI_Scatterv(send.data(), counts.data(), offsets.data(), MPI_DOUBLE, block.coordinates.data(),
               static_cast<int>(block.coordinates.size()), MPI_DOUBLE, 0, group.comm);
  return block;
}

void RankRows::GatherPointIds() {
  Group& group = TheGroup();
  const int counts[2] = {static_cast<int>(ids_.size()), own_};
  std::vector<int> all(2 * static_cast<size_t>(group.size));
  MPI_Gather(counts, 2, MPI_INT, all.data(), 2, MPI_INT, 0, group.comm);
  point_counts_.assign(group.size, 0);
  own_counts_.assign(group.size, 0);
  if (group.rank == 0) {
    for (int r = 0; r < group.size; ++r) {
      point_counts_[r] = all[2 * r];
      own_counts_[r] = all[2 * r + 1];
    }
  }
  point_offsets_ = Displacements(point_counts_);
  point_ids_.assign(group.rank == 0 ? static_cast<size_t>(point_offsets_[group.size - 1]) +
                                          point_counts_[group.size - 1]
                                    : 0,
                    0);
  MPI_Gatherv(ids_.data(), static_cast<int>(ids_.size()), MPI_INT, point_ids_.data(),
              point_counts_.data(), point_offsets_.data(), MPI_INT, 0, group.comm);
  if (group.rank == 0) halo_points_ = static_cast<long long>(point_ids_.size()) - n_;
}

void RankRows::BuildDirectory() {
  Group& group = TheGroup();
  std::vector<int> destination(own_), items(2 * static_cast<size_t>(own_));
  for (int a = 0; a < own_; ++a) {
    destination[a] = RowOwner(n_, ids_[a]);
    items[2 * a] = ids_[a];
    items[2 * a + 1] = a;
  }
  std::vector<int> from;
  const std::vector<int> received = SendToRanks(destination, items, 2, &from);
  const int begin = RowBegin(n_, group.rank);
  directory_rank_.assign(RowBegin(n_, group.rank + 1) - begin, -1);
  directory_row_.assign(directory_rank_.size(), -1);
  size_t t = 0;
  for (int r = 0; r < group.size; ++r) {
    for (int c = 0; c < from[r]; ++c, ++t) {
      directory_rank_[received[2 * t] - begin] = r;
      directory_row_[received[2 * t] - begin] = received[2 * t + 1];
    }
  }
}

void RankRows::PlanHaloExchange() {
  Group& group = TheGroup();
  std::vector<int> destination, items;
  for (int a = own_; a < static_cast<int>(ids_.size()); ++a) {
    destination.push_back(RowOwner(n_, ids_[a]));
    items.insert(items.end(), {ids_[a], a});
  }
  std::vector<int> from;
  const std::vector<int> asked = SendToRanks(destination, items, 2, &from);
  const int begin = RowBegin(n_, group.rank);
  destination.clear();
  items.clear();
  size_t t = 0;
  for (int r = 0; r < group.size; ++r) {
    for (int c = 0; c < from[r]; ++c, ++t) {
      const int id = asked[2 * t] - begin;
      destination.push_back(directory_rank_[id]);
      items.insert(items.end(), {directory_row_[id], r, asked[2 * t + 1]});
    }
  }
  const std::vector<int> wanted = SendToRanks(destination, items, 3);
  const size_t count = wanted.size() / 3;
  std::vector<size_t> order(count);
  for (size_t q = 0; q < count; ++q) order[q] = q;
  std::sort(order.begin(), order.end(), [&wanted](size_t p, size_t q) {
    return std::make_pair(wanted[3 * p + 1], wanted[3 * p + 2]) <
           std::make_pair(wanted[3 * q + 1], wanted[3 * q + 2]);
  });
  send_rows_.resize(count);
  send_counts_.assign(group.size, 0);
  destination.resize(count);
  items.resize(count);
  for (size_t q = 0; q < count; ++q) {
    const size_t w = order[q];
    send_rows_[q] = wanted[3 * w];
    ++send_counts_[wanted[3 * w + 1]];
    destination[q] = wanted[3 * w + 1];
    items[q] = wanted[3 * w + 2];
  }
  send_offsets_ = Displacements(send_counts_);
  receive_slots_ = SendToRanks(destination, items, 1, &receive_counts_);
  receive_offsets_ = Displacements(receive_counts_);
}

void RankRows::ShareHalo(std::vector<double>* values, int width) const {
  Group& group = TheGroup();
  std::vector<double> send(send_rows_.size() * width);
  for (size_t q = 0; q < send_rows_.size(); ++q)
    std::copy_n(values->begin() + static_cast<size_t>(send_rows_[q]) * width, width,
                send.begin() + q * width);
  std::vector<int> send_counts(group.size), send_offsets(group.size), receive_counts(group.size),
      receive_offsets(group.size);
  for (int r = 0; r < group.size; ++r) {
    send_counts[r] = send_counts_[r] * width;
    send_offsets[r] = send_offsets_[r] * width;
    receive_counts[r] = receive_counts_[r] * width;
    receive_offsets[r] = receive_offsets_[r] * width;
  }
  std::vector<double> received(receive_slots_.size() * width);
  MPI_Alltoallv(send.data(), send_counts.data(), send_offsets.data(), MPI_DOUBLE, received.data(),
                receive_counts.data(), receive_offsets.data(), MPI_DOUBLE, group.comm);
  for (size_t q = 0; q < receive_slots_.size(); ++q)
    std::copy_n(received.begin() + q * width, width,
                values->begin() + static_cast<size_t>(receive_slots_[q]) * width);
}

void RankRows::RouteToOwners(const std::vector<int>& samples, const std::vector<double>& values,
                             int width, std::vector<double>* own_values) const {
  const int begin = RowBegin(n_, TheGroup().rank);
  std::vector<int> destination(samples.size());
  std::vector<double> items(samples.size() * (width + 1));
  for (size_t t = 0; t < samples.size(); ++t) {
    destination[t] = RowOwner(n_, samples[t]);
    items[t * (width + 1)] = samples[t];
    std::copy_n(values.begin() + t * width, width, items.begin() + t * (width + 1) + 1);
  }
  std::vector<double> at_directory = SendToRanks(destination, items, width + 1);
  const size_t count = at_directory.size() / (width + 1);
  destination.resize(count);
  for (size_t t = 0; t < count; ++t) {
    const int id = static_cast<int>(at_directory[t * (width + 1)]) - begin;
    destination[t] = directory_rank_[id];
    at_directory[t * (width + 1)] = directory_row_[id];
  }
  const std::vector<double> at_owner = SendToRanks(destination, at_directory, width + 1);
  for (size_t t = 0; t < at_owner.size() / (width + 1); ++t) {
    const size_t row = static_cast<size_t>(at_owner[t * (width + 1)]);
    std::copy_n(at_owner.begin() + t * (width + 1) + 1, width, own_values->begin() + row * width);
  }
}

void RankRows::ShareBlockOutputs(const Eigen::RowVectorXd* offset) {
  Group& group = TheGroup();
  int m = block_width_;
  std::vector<double> shift(static_cast<size_t>(m), 0.0);
  if (group.rank == 0)
    for (int o = 0; o < m; ++o) shift[o] = (*offset)[o];
  MPI_Bcast(shift.data(), m, MPI_DOUBLE, 0, group.comm);
  m_ = m;
  outputs_.resize(static_cast<size_t>(own_) * m);
  for (int a = 0; a < own_; ++a)
    for (int o = 0; o < m; ++o) {
      const size_t at = static_cast<size_t>(a) * m + o;
      outputs_[at] = block_outputs_[at] - shift[o];
    }
  alpha_.clear();
}

void RankRows::ShareOutputs(const Eigen::MatrixXd* outputs) {
  Group& group = TheGroup();
  int m = group.rank == 0 ? static_cast<int>(outputs->cols()) : 0;
  MPI_Bcast(&m, 1, MPI_INT, 0, group.comm);
  m_ = m;
  const std::vector<double> received = ScatterPointValues(
      [outputs, m](int id, double* out) {
        for (int o = 0; o < m; ++o) out[o] = (*outputs)(id, o);
      },
      m);
  outputs_.assign(received.begin(), received.begin() + static_cast<size_t>(own_) * m);
  alpha_.clear();
}

Eigen::MatrixXd RankRows::GatherSolution() const {
  const int m = m_;
  Eigen::MatrixXd alpha;
  if (TheGroup().rank == 0) alpha.resize(n_, m);
  GatherOwnRows(alpha_.data(), m, [&](int id, const double* row) {
    for (int o = 0; o < m; ++o) alpha(id, o) = row[o];
  });
  return alpha;
}

void RankRows::ShareInverseDiagonal(const Eigen::VectorXd* diagonal) {
  const std::vector<double> received =
      ScatterPointValues([diagonal](int id, double* out) { *out = (*diagonal)[id]; }, 1);
  inverse_diagonal_.assign(received.begin(), received.begin() + own_);
}

void RankRows::FindNeighbours() {
  const Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>
      local(local_points_.data(), static_cast<Eigen::Index>(ids_.size()), dims_);
  const Eigen::MatrixXd scaled = ScaledInputs(Eigen::MatrixXd(local), kernel_);
  const SparseMatrix near =
      CrossNeighbourPattern(scaled, scaled.topRows(own_), kernel_.support_radius());
  pointers_.assign(own_ + 1, 0);
  columns_.resize(static_cast<size_t>(near.nonZeros()));
  for (int a = 0; a < own_; ++a) {
    pointers_[a + 1] = near.outerIndexPtr()[a + 1];
    int* begin = &columns_[0] + near.outerIndexPtr()[a];
    int* end = &columns_[0] + near.outerIndexPtr()[a + 1];
    std::copy(near.innerIndexPtr() + near.outerIndexPtr()[a],
              near.innerIndexPtr() + near.outerIndexPtr()[a + 1], begin);
    std::sort(begin, end, [this](int p, int q) { return ids_[p] < ids_[q]; });
  }
}

double RankRows::ShareKernel(const Kernel* kernel, bool changed) {
  if (ReceiveKernel(kernel, changed)) ComputeBase();
  return kernel_.noise_variance();
}

bool RankRows::ReceiveKernel(const Kernel* kernel, bool changed) {
  Group& group = TheGroup();
  int flags[4] = {0, 0, 0, 0};  // type, smoothness, kernel changed, input scales
  std::vector<double> numbers;  // g2, scale, w2, input scales
  if (group.rank == 0) {
    flags[0] = static_cast<int>(kernel->type());
    flags[1] = kernel->smoothness();
    flags[2] = changed ? 1 : 0;
    flags[3] = static_cast<int>(kernel->input_scales().size());
    const double scale = kernel->type() == KernelType::kWendland ? kernel->support_radius()
                                                                 : kernel->length_scale2();
    numbers = {kernel->signal_variance(), scale, kernel->noise_variance()};
    numbers.insert(numbers.end(), kernel->input_scales().begin(), kernel->input_scales().end());
  }
  MPI_Bcast(flags, 4, MPI_INT, 0, group.comm);
  numbers.resize(3 + flags[3]);
  MPI_Bcast(numbers.data(), static_cast<int>(numbers.size()), MPI_DOUBLE, 0, group.comm);
  if (flags[2] != 0) {
    kernel_ =
        Kernel::Of(static_cast<KernelType>(flags[0]), numbers[0], numbers[1], numbers[2], flags[1]);
    kernel_.set_input_scales(std::vector<double>(numbers.begin() + 3, numbers.end()));
  }
  kernel_.set_noise_variance(numbers[2]);
  return flags[2] != 0;
}

void RankRows::ComputeBase() {
  for (int a = 0; a < own_; ++a)
    for (int e = pointers_[a]; e < pointers_[a + 1]; ++e)
      base_[e] = kernel_.Evaluate(Point(a), Point(columns_[e]), dims_);
}

std::vector<double> RankRows::ScatterPointValues(
    const std::function<void(int id, double* out)>& values, int width) const {
  Group& group = TheGroup();
  std::vector<double> send;
  std::vector<int> counts(group.size), offsets(group.size);
  if (group.rank == 0) {
    send.resize(point_ids_.size() * static_cast<size_t>(width));
    for (size_t p = 0; p < point_ids_.size(); ++p) values(point_ids_[p], &send[p * width]);
    for (int r = 0; r < group.size; ++r) {
      counts[r] = point_counts_[r] * width;
      offsets[r] = point_offsets_[r] * width;
    }
  }
  std::vector<double> local(ids_.size() * static_cast<size_t>(width));
  MPI_Scatterv(send.data(), counts.data(), offsets.data(), MPI_DOUBLE, local.data(),
               static_cast<int>(local.size()), MPI_DOUBLE, 0, group.comm);
  return local;
}

std::vector<int> RankRows::row_ranks() const {
  std::vector<int> owner(point_ids_.empty() ? 0 : n_, -1);
  for (size_t r = 0; r < own_counts_.size(); ++r)
    for (int a = 0; a < own_counts_[r]; ++a)
      owner[point_ids_[point_offsets_[r] + a]] = static_cast<int>(r);
  return owner;
}

}  // namespace internal
}  // namespace levgp
