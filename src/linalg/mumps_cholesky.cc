// MUMPS behind the Factorization contract, and the MPI plumbing of "rank 0 drives, the other ranks
// follow" (mpi_session.h). The only file that includes MUMPS's headers; mpi.h comes in with the
// exchange helpers (mpi_exchange.h) it shares with the partition (spatial_cut.h).
//
// Protocol: each collective step starts with a header {step, instance, argument} that rank 0
// broadcasts; ranks > 0 wait for it in ServeWorkers and then run the same step body as rank 0 on
// their copy of the instance. The bodies hold every other collective call (scatters of the entries,
// the MUMPS calls), in the same order on every rank, so the ranks can never disagree on what comes
// next. MUMPS's INFOG and RINFOG are global (the same on every rank), so only rank 0 reads them.
#include "levgp/linalg/mumps_cholesky.h"

#include <dmumps_c.h>
#include <mpi.h>
#include <time.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <limits>
#include <map>
#include <memory>
#include <numeric>
#include <sstream>
#include <stdexcept>
#include <vector>

#include "kernels/neighbour_conditional.h"
#include "kernels/neighbour_median.h"
#include "kernels/parallel.h"
#include "levgp/kernels/kernel.h"
#include "levgp/kernels/neighbour_search.h"
#include "levgp/kernels/sparse_matrix.h"
#include "levgp/linalg/rank_samples.h"
#include "linalg/mpi_exchange.h"
#include "linalg/mpi_group.h"
#include "linalg/mpi_internal.h"
#include "linalg/probe_signs.h"
#include "linalg/rank_colouring.h"
#include "linalg/spatial_cut.h"

namespace levgp {
namespace {

using internal::Displacements;
using internal::ExchangeItems;

// MUMPS's arrays are documented 1-based (ICNTL(7) is icntl[6]).
MUMPS_INT& Icntl(DMUMPS_STRUC_C& id, int i) { return id.icntl[i - 1]; }
MUMPS_INT Infog(const DMUMPS_STRUC_C& id, int i) { return id.infog[i - 1]; }
double Rinfog(const DMUMPS_STRUC_C& id, int i) { return id.rinfog[i - 1]; }

constexpr MUMPS_INT kJobInit = -1;
constexpr MUMPS_INT kJobEnd = -2;
constexpr MUMPS_INT kJobAnalyse = 1;
constexpr MUMPS_INT kJobFactorize = 2;
constexpr MUMPS_INT kJobSolve = 3;

enum Step : int {
  kCreate = 1,
  kDestroy,
  kAnalyse,
  kFactorize,
  kSolve,
  kInverse,
  kProbeSetup,
  kProbeBlock,
  kAnalyseKernel,
  kFactorizeKernel,
  kConditionals,
  kGatherPattern,
  kShareOutputs,
  kSolveShared,
  kGatherSolution,
  kShareDiagonal,
  kScoreMoves,
  kStochasticGradient,
  kColourRows,
  kGatherColours,
  kNeighbourMedians,
  kRankTask,
  kStop
};

// The process-wide MPI state: levgp's own communicator, so that its broadcasts never match a
// collective call of the user's program on MPI_COMM_WORLD.
struct Group {
  MPI_Comm comm = MPI_COMM_NULL;
  int rank = 0;
  int size = 1;
  int next_instance = 1;
};

Group& TheGroup() {
  static Group group;
  return group;
}

void FinalizeAtExit() {
  int finalized = 0;
  MPI_Finalized(&finalized);
  if (!finalized) MPI_Finalize();
}

// Initialises MPI (a group of one when no launcher started the process) and levgp's communicator.
// MPI is called from the main thread only (OpenMP regions never call it): MPI_THREAD_FUNNELED.
bool EnsureMpi(int* argc, char*** argv) {
  int initialized = 0;
  MPI_Initialized(&initialized);
  bool here = false;
  if (!initialized) {
    int provided = 0;
    MPI_Init_thread(argc, argv, MPI_THREAD_FUNNELED, &provided);
    here = true;
  }
  Group& group = TheGroup();
  if (group.comm == MPI_COMM_NULL) {
    MPI_Comm_dup(MPI_COMM_WORLD, &group.comm);
    MPI_Comm_rank(group.comm, &group.rank);
    MPI_Comm_size(group.comm, &group.size);
  }
  return here;
}

// Rank 0 announces a step; ranks > 0 wait for it. Ranks > 0 may wait through the whole of rank 0's
// own work (assembly, gradients, the optimisers), so they poll with short sleeps instead of MPI's
// busy wait, which would take a core from rank 0's threads.
void BroadcastHeader(int header[3]) {
  Group& group = TheGroup();
  MPI_Request request;
  MPI_Ibcast(header, 3, MPI_INT, 0, group.comm, &request);
  if (group.rank == 0) {
    MPI_Wait(&request, MPI_STATUS_IGNORE);
    return;
  }
  int done = 0;
  const timespec pause{0, 200000};  // 0.2 ms: negligible against any factorisation
  while (true) {
    MPI_Test(&request, &done, MPI_STATUS_IGNORE);
    if (done) return;
    nanosleep(&pause, nullptr);
  }
}

std::string Meaning(int infog1) {
  switch (infog1) {
    case -5:
    case -7:
    case -13:
      return "MUMPS could not allocate its workspace (out of memory)";
    case -6:
      return "the matrix is structurally singular";
    case -8:
    case -9:
      return "MUMPS's workspace was too small even after enlarging it (ICNTL(14))";
    case -10:
      return "the matrix is numerically singular: not positive definite";
    case -16:
      return "the order N is out of range";
    case -40:
      return "the matrix is not positive definite (a negative pivot in the ScaLAPACK root)";
    default:
      return "see the MUMPS users' guide, error diagnostics";
  }
}

std::string MumpsError(const char* phase, const DMUMPS_STRUC_C& id) {
  std::ostringstream s;
  s << "MUMPS " << phase << " failed: INFOG(1) = " << Infog(id, 1)
    << ", INFOG(2) = " << Infog(id, 2) << " (" << Meaning(Infog(id, 1)) << ")";
  return s.str();
}

// The ordering code of an Instance: ICNTL(7), or kParallelCode for the parallel analysis.
constexpr int kParallelCode = -1;

const char* OrderingName(int infog7) {
  switch (infog7) {
    case 0:
      return "amd";
    case 2:
      return "amf";
    case 3:
      return "scotch";
    case 4:
      return "pord";
    case 5:
      return "metis";
    case 6:
      return "qamd";
    default:
      return "mumps";
  }
}

// Rank r's block of rows, [RowBegin(n, r), RowBegin(n, r + 1)): contiguous, as even as possible.
int RowBegin(int n, int r) {
  return static_cast<int>(static_cast<long long>(n) * r / TheGroup().size);
}

// The rank whose block holds row i.
int RowOwner(int n, int i) {
  const int size = TheGroup().size;
  int r = static_cast<int>((static_cast<long long>(i) + 1) * size / std::max(n, 1));
  r = std::min(std::max(r, 0), size - 1);
  while (r > 0 && RowBegin(n, r) > i) --r;
  while (r + 1 < size && RowBegin(n, r + 1) <= i) ++r;
  return r;
}

// The counts and first slots of the ranks' row blocks (RowBegin) in a buffer of `width` values
// per row, as the scatters and gathers by row block take them.
void RowBlocks(int n, int width, std::vector<int>* counts, std::vector<int>* offsets) {
  const int size = TheGroup().size;
  counts->resize(size);
  offsets->resize(size);
  for (int r = 0; r < size; ++r) {
    (*offsets)[r] = RowBegin(n, r) * width;
    (*counts)[r] = (RowBegin(n, r + 1) - RowBegin(n, r)) * width;
  }
}

// Hutchinson's estimate from the per-probe samples of one trace (samples[p * stride], p <
// probes): data - m/2 mean, and its standard error m/2 sd / sqrt(probes), as
// MarginalLikelihood::StochasticGradients finishes its own.
void FinishTrace(double data, const double* samples, int probes, int stride, double m,
                 double* value, double* standard_error) {
  double mean = 0.0;
  for (int p = 0; p < probes; ++p) mean += samples[p * stride];
  mean /= probes;
  double spread = 0.0;
  for (int p = 0; p < probes; ++p)
    spread += (samples[p * stride] - mean) * (samples[p * stride] - mean);
  *value = data - 0.5 * m * mean;
  *standard_error = 0.5 * m * std::sqrt(spread / ((probes - 1.0) * probes));
}

// The entries of a lower triangle grouped by the rank that owns their row (owner[i]): per rank
// the count and first slot, and per slot MUMPS's 1-based row and column and (when asked) the
// entry's storage index in `pattern`.
void SplitEntries(const SparseMatrix& pattern, const std::vector<int>& owner, int ranks,
                  std::vector<int>* counts, std::vector<int>* offsets, std::vector<MUMPS_INT>* rows,
                  std::vector<MUMPS_INT>* cols, std::vector<int>* storage) {
  const int n = static_cast<int>(pattern.rows());
  const int* outer = pattern.outerIndexPtr();
  const int* inner = pattern.innerIndexPtr();
  counts->assign(ranks, 0);
  for (int j = 0; j < n; ++j)
    for (int k = outer[j]; k < outer[j + 1]; ++k) ++(*counts)[owner[inner[k]]];
  *offsets = Displacements(*counts);
  const int nnz = outer[n];
  rows->resize(nnz);
  cols->resize(nnz);
  if (storage) storage->assign(nnz, 0);
  std::vector<int> fill = *offsets;
  for (int j = 0; j < n; ++j) {
    for (int k = outer[j]; k < outer[j + 1]; ++k) {
      const int slot = fill[owner[inner[k]]]++;
      if (storage) (*storage)[slot] = k;
      (*rows)[slot] = inner[k] + 1;
      (*cols)[slot] = j + 1;
    }
  }
}

// internal::ExchangeItems over levgp's communicator.
template <typename T>
std::vector<T> SendToRanks(const std::vector<int>& destination, const std::vector<T>& items,
                           int width, std::vector<int>* from = nullptr) {
  return ExchangeItems(TheGroup().comm, destination, items, width, from);
}

// One MUMPS instance, the same on every rank. Rank 0 passes the matrices; ranks > 0 pass nothing
// and receive their entries in the step bodies.
class Instance {
 public:
  explicit Instance(int icntl7) {
    Group& group = TheGroup();
    id_.comm_fortran = static_cast<MUMPS_INT>(MPI_Comm_c2f(group.comm));
    id_.par =
        1;  // rank 0 works too: on two ranks, a host that only drove would idle half the machine
    id_.sym = 1;  // symmetric positive definite: Cholesky without pivoting
    id_.job = kJobInit;
    dmumps_c(&id_);
    // Silence: errors come back through INFOG and are reported by the caller, as CHOLMOD's are.
    Icntl(id_, 1) = -1;
    Icntl(id_, 2) = -1;
    Icntl(id_, 3) = -1;
    Icntl(id_, 4) = 0;
    // The sequential ordering is METIS when the parallel analysis is asked for: MUMPS falls back
    // to it in a build without PT-Scotch.
    Icntl(id_, 7) = icntl7 == kParallelCode ? 5 : icntl7;
    // No scaling: a kernel matrix has a constant diagonal already, and the determinant then needs
    // no correction.
    Icntl(id_, 8) = 0;
    Icntl(id_, 18) =
        3;  // distributed assembled input: pattern at analysis, values at factorisation
    Icntl(id_, 20) = 0;  // dense right-hand sides ...
    Icntl(id_, 21) = 0;  // ... and solutions, on rank 0
    // Sequential analysis: MUMPS gathers the graph on rank 0 and orders it there. Parallel: every
    // rank orders its part of the graph with PT-Scotch (ICNTL(29) = 1), so no rank holds it all.
    Icntl(id_, 28) = icntl7 == kParallelCode ? 2 : 1;
    Icntl(id_, 29) = 1;
    Icntl(id_, 33) = 1;  // the determinant, for log det K
    initialized_ = Infog(id_, 1) >= 0;
  }
  ~Instance() {
    id_.job = kJobEnd;
    dmumps_c(&id_);
  }
  Instance(const Instance&) = delete;
  Instance& operator=(const Instance&) = delete;

  bool initialized() const { return initialized_; }
  const DMUMPS_STRUC_C& id() const { return id_; }

  // Rows are cut into `size` contiguous blocks; rank r gets the lower-triangle entries of its rows.
  void Analyse(const SparseMatrix* lower) {
    Group& group = TheGroup();
    std::vector<int> counts(group.size, 0), offsets(group.size, 0);
    std::vector<MUMPS_INT> send_rows, send_cols;
    if (group.rank == 0) {
      const int n = static_cast<int>(lower->rows());
      std::vector<int> owner(n);
      for (int r = 0; r < group.size; ++r)
        for (int i = RowBegin(n, r); i < RowBegin(n, r + 1); ++i) owner[i] = r;
      SplitEntries(*lower, owner, group.size, &counts, &offsets, &send_rows, &send_cols, &order_);
      counts_ = counts;
      offsets_ = offsets;
      id_.n = n;
    }
    int local = 0;
    MPI_Scatter(counts.data(), 1, MPI_INT, &local, 1, MPI_INT, 0, group.comm);
    rows_.resize(local);
    cols_.resize(local);
    values_.resize(local);
    const MPI_Datatype index_type = sizeof(MUMPS_INT) == 8 ? MPI_INT64_T : MPI_INT;
    MPI_Scatterv(send_rows.data(), counts.data(), offsets.data(), index_type, rows_.data(), local,
                 index_type, 0, group.comm);
    MPI_Scatterv(send_cols.data(), counts.data(), offsets.data(), index_type, cols_.data(), local,
                 index_type, 0, group.comm);
    AnalyseEntries();
  }

  void Factorize(const SparseMatrix* lower, int icntl14) {
    Group& group = TheGroup();
    std::vector<double> send;
    if (group.rank == 0) {
      const double* values = lower->valuePtr();
      send.resize(order_.size());
      for (size_t slot = 0; slot < order_.size(); ++slot) send[slot] = values[order_[slot]];
    }
    MPI_Scatterv(send.data(), counts_.data(), offsets_.data(), MPI_DOUBLE, values_.data(),
                 static_cast<int>(values_.size()), MPI_DOUBLE, 0, group.comm);
    id_.a_loc = values_.data();
    Icntl(id_, 14) = icntl14;
    id_.job = kJobFactorize;
    dmumps_c(&id_);
  }

  // rhs (rank 0: n x nrhs, overwritten by the solution).
  void Solve(Eigen::MatrixXd* rhs) {
    if (TheGroup().rank == 0) {
      id_.rhs = rhs->data();
      id_.nrhs = static_cast<MUMPS_INT>(rhs->cols());
      id_.lrhs = static_cast<MUMPS_INT>(rhs->rows());
    }
    id_.job = kJobSolve;
    dmumps_c(&id_);
    id_.rhs = nullptr;
  }

  // Assembly on the ranks (Factorization::AnalyseKernel). Rank 0 sends each rank a block of
  // consecutive rows (the directory's, RowBegin) with the kernel; the ranks then cut space into
  // one spatially coherent block each and find their halos, the points of other blocks within the
  // support of one of theirs (spatial_cut.h), so that no rank orders or searches all the points.
  // Each rank holds its own rows first, then the halo, both in increasing sample order, finds its
  // rows' neighbours among them by the criterion of NeighbourPattern (so the pattern is K's, entry
  // for entry) and keeps them in increasing sample order, so that its local predictives add in the
  // order of the one-process loop. MUMPS gets each rank's entries (i, j) with j <= i. Rank 0 keeps
  // only which points each rank holds, to send per-point values (leverages, weights) and place
  // what returns.
  //
  // With `samples` (a RankSamples handle) the points are the ranks' own blocks of the data set
  // (rank_samples.h) instead of rank 0's, and the outputs travel with them through the cut, to be
  // shared by ShareBlockOutputs: no process ever holds all of X or Y.
  void AnalyseKernel(const Kernel* kernel, const Eigen::MatrixXd* points, int samples = 0) {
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
    if (group.rank == 0) id_.n = sizes[0];
    n_ = sizes[0];
    dims_ = sizes[1];
    ReceiveKernel(kernel, true);
    internal::RankPoints own;
    if (block != nullptr) {
      own.ids.resize(block->rows());
      std::iota(own.ids.begin(), own.ids.end(), static_cast<int>(block->first_row));
      own.coordinates = block->inputs;
      own.values = block->values;
      own.width = block->outputs;
    } else {
      own = ScatterRowBlocks(points);
    }
    internal::CutSpace(group.comm, kernel_, dims_, &own);
    block_outputs_ = std::move(own.values);
    block_width_ = own.width;
    const internal::RankPoints halo =
        internal::FindHalo(group.comm, kernel_, dims_, own, kernel_.support_radius());
    own_ = own.size();
    ids_ = std::move(own.ids);
    ids_.insert(ids_.end(), halo.ids.begin(), halo.ids.end());
    local_points_ = std::move(own.coordinates);
    local_points_.insert(local_points_.end(), halo.coordinates.begin(), halo.coordinates.end());
    GatherPointIds();
    FindNeighbours();
    base_.assign(columns_.size(), 0.0);
    ComputeBase();
    rows_.clear();
    cols_.clear();
    ForEachLowerEntry([this](int a, int e) {
      rows_.push_back(ids_[a] + 1);
      cols_.push_back(ids_[columns_[e]] + 1);
    });
    values_.assign(rows_.size(), 0.0);
    order_.clear();  // the values of Factorize's path would go to other ranks now
    counts_.clear();
    offsets_.clear();
    BuildDirectory();
    PlanHaloExchange();
    m_ = 0;
    outputs_.clear();
    alpha_.clear();
    inverse_diagonal_.clear();
    AnalyseEntries();
  }

  // Rank 0 sends rank r the rows [RowBegin(n, r), RowBegin(n, r + 1)) of the points.
  internal::RankPoints ScatterRowBlocks(const Eigen::MatrixXd* points) {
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

  // Rank 0 learns which points each rank holds (point_ids_ and its runs) from the ranks.
  void GatherPointIds() {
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

  // The directory of the samples in [RowBegin(n, rank), RowBegin(n, rank + 1)): which rank holds
  // each as one of its rows, and at which local index. Values MUMPS leaves on any rank (its
  // distributed solutions) find their row through it.
  void BuildDirectory() {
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

  // The halo exchange: every halo point asks the directory for its owner, which learns which of
  // its rows each rank needs (send_rows_, grouped by rank, in the order of the asking rank's
  // slots) and tells each rank where they land (receive_slots_, grouped by source rank).
  void PlanHaloExchange() {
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

  // Collective: the halo rows of `values` ((own + halo) x width, row-major) from their owners.
  void ShareHalo(std::vector<double>* values, int width) {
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

  // Collective: `width` values per sample of `samples`, from wherever they are, into this rank's
  // rows of own_values (own_ x width): through the directory (one hop) to the owner (another).
  void RouteToOwners(const std::vector<int>& samples, const std::vector<double>& values, int width,
                     std::vector<double>* own_values) {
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

  // Factorization::ShareOutputsOnRanks: Y of the own rows is what came with them through the cut,
  // minus rank 0's offset (one value per output).
  int block_width() const { return block_width_; }
  void ShareBlockOutputs(const Eigen::RowVectorXd* offset) {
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

  // Factorization::ShareOutputs: rank 0 sends each rank its rows of Y.
  void ShareOutputs(const Eigen::MatrixXd* outputs) {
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

  // K X = R with R's rows as right-hand sides where they live (ICNTL(20) = 10; own_rhs: this
  // rank's own rows, row-major, `width` each) and the solution left distributed (ICNTL(21) = 1),
  // then sent to the rows' owners and halos: *solution holds X's rows of this rank's points (own
  // rows first, row-major). False (on every rank) when MUMPS failed.
  bool SolveOnRows(const std::vector<double>& own_rhs, int width, std::vector<double>* solution) {
    const int leading = std::max(own_, 1);
    std::vector<MUMPS_INT> rhs_rows(leading);
    std::vector<double> rhs(static_cast<size_t>(leading) * std::max(width, 1), 0.0);
    for (int a = 0; a < own_; ++a) {
      rhs_rows[a] = ids_[a] + 1;
      for (int o = 0; o < width; ++o)
        rhs[static_cast<size_t>(o) * leading + a] = own_rhs[static_cast<size_t>(a) * width + o];
    }
    std::vector<MUMPS_INT> rows;
    std::vector<double> distributed;
    if (!SolveDistributed(&rhs_rows, &rhs, own_, width, &rows, &distributed)) return false;
    const int solution_rows = id_.info[22];
    const int solution_leading = std::max(solution_rows, 1);
    std::vector<int> samples(solution_rows);
    std::vector<double> values(static_cast<size_t>(solution_rows) * width);
    for (int k = 0; k < solution_rows; ++k) {
      samples[k] = static_cast<int>(rows[k]) - 1;
      for (int o = 0; o < width; ++o)
        values[static_cast<size_t>(k) * width + o] =
            distributed[static_cast<size_t>(o) * solution_leading + k];
    }
    solution->assign(ids_.size() * width, 0.0);
    RouteToOwners(samples, values, width, solution);  // the own rows come first
    ShareHalo(solution, width);
    return true;
  }

  // Factorization::SolveSharedOutputs: alpha = K^-1 Y on the ranks (SolveOnRows). Rank 0
  // receives sum Y o alpha. False (on every rank) when MUMPS failed.
  bool SolveShared(double* data_fit) {
    Group& group = TheGroup();
    if (!SolveOnRows(outputs_, m_, &alpha_)) return false;
    double local = 0.0, total = 0.0;
    for (size_t t = 0; t < static_cast<size_t>(own_) * m_; ++t) local += outputs_[t] * alpha_[t];
    MPI_Reduce(&local, &total, 1, MPI_DOUBLE, MPI_SUM, 0, group.comm);
    if (data_fit) *data_fit = total;
    return true;
  }

  // Factorization::StochasticGradientOnRows: each rank builds its points' rows of the probes Z
  // (probe_signs.h, so no probe travels), solves K U = Z on the ranks, and runs the one-process
  // loop of MarginalLikelihood::StochasticGradients over its own rows' entries: the leverage
  // terms of row i from the whole row (dK_ij/dg_i = dM_i B_ij feeds g_i alone), the
  // hyperparameter terms from its lower entries (j <= i). Rank 0 gathers the rows' gradients and
  // standard errors and reduces the hyperparameter terms. Sums run over a fixed cut of the rows
  // into parts, added in part order, so that the result does not depend on the thread count.
  bool StochasticGradientRows(const StochasticGradientQuery* query, StochasticGradient* result) {
    Group& group = TheGroup();
    unsigned long long numbers[5] = {0, 0, 0, 0, 0};  // probes, seed, evaluation, leverage, hyper
    if (group.rank == 0) {
      numbers[0] = static_cast<unsigned long long>(query->probes);
      numbers[1] = query->seed;
      numbers[2] = static_cast<unsigned long long>(query->evaluation);
      numbers[3] = query->leverage ? 1 : 0;
      numbers[4] = query->hyper ? 1 : 0;
    }
    MPI_Bcast(numbers, 5, MPI_UNSIGNED_LONG_LONG, 0, group.comm);
    const int probes = static_cast<int>(numbers[0]);
    const bool want_leverage = numbers[3] != 0, want_hyper = numbers[4] != 0;
    const size_t local = ids_.size();
    std::vector<double> z(local * probes);
    for (size_t a = 0; a < local; ++a)
      for (int p = 0; p < probes; ++p)
        z[a * probes + p] =
            internal::ProbeSign(numbers[1], static_cast<int>(numbers[2]), p, ids_[a]);
    std::vector<double> u;
    if (!SolveOnRows(z, probes, &u)) return false;
    const ModulationTable table(modulation_, local_leverage_);
    const int m = m_;
    const int num_hyper = kernel_.NumHyperparameters();
    const double noise = kernel_.noise_variance();
    constexpr int kParts = 64;
    std::vector<double> rows(2 * static_cast<size_t>(own_), 0.0);  // gradient, stderr per row
    // Per part: the data terms (num_hyper), then the trace terms (probes x num_hyper).
    const size_t stride = static_cast<size_t>(num_hyper) * (1 + probes);
    std::vector<double> hyper_parts(want_hyper ? kParts * stride : 0, 0.0);
    const int threads = internal::ThreadCount(
        0, (want_hyper ? 50.0 : 10.0) * static_cast<double>(columns_.size()) * probes);
#pragma omp parallel for schedule(dynamic, 1) num_threads(threads) if (threads > 1)
    for (int part = 0; part < kParts; ++part) {
      std::vector<double> trace(probes), q(probes), base_gradient(std::max(num_hyper - 1, 1));
      double* hyper = want_hyper ? &hyper_parts[part * stride] : nullptr;
      const int begin = static_cast<int>(static_cast<long long>(own_) * part / kParts);
      const int end = static_cast<int>(static_cast<long long>(own_) * (part + 1) / kParts);
      for (int a = begin; a < end; ++a) {
        double data = 0.0;
        std::fill(trace.begin(), trace.end(), 0.0);
        const double* ua = &u[static_cast<size_t>(a) * probes];
        const double* za = &z[static_cast<size_t>(a) * probes];
        for (int e = pointers_[a]; e < pointers_[a + 1]; ++e) {
          const int j = columns_[e];
          const double b = base_[e];
          double w = 0.0;
          for (int o = 0; o < m; ++o)
            w += alpha_[static_cast<size_t>(a) * m + o] * alpha_[static_cast<size_t>(j) * m + o];
          w *= 0.5;
          const double* uj = &u[static_cast<size_t>(j) * probes];
          const double* zj = &z[static_cast<size_t>(j) * probes];
          for (int p = 0; p < probes; ++p) q[p] = 0.5 * (ua[p] * zj[p] + uj[p] * za[p]);
          if (want_leverage && j != a) {
            const double slope = 2.0 * table.Derivative(a, j) * b;
            data += w * slope;
            for (int p = 0; p < probes; ++p) trace[p] += slope * q[p];
          }
          if (want_hyper && ids_[j] <= ids_[a]) {
            const double multiplicity = j == a ? 1.0 : 2.0;
            kernel_.GradientGivenValue(Point(a), Point(j), dims_, b, base_gradient.data());
            const double mod = table.Value(a, j);
            for (int h = 0; h + 1 < num_hyper; ++h) {
              const double dk = multiplicity * mod * base_gradient[h];
              hyper[h] += w * dk;
              for (int p = 0; p < probes; ++p) hyper[num_hyper * (1 + p) + h] += dk * q[p];
            }
            if (j == a) {
              hyper[num_hyper - 1] += w * noise;
              for (int p = 0; p < probes; ++p)
                hyper[num_hyper * (1 + p) + num_hyper - 1] += noise * q[p];
            }
          }
        }
        if (want_leverage) {
          FinishTrace(data, trace.data(), probes, 1, m, &rows[2 * static_cast<size_t>(a)],
                      &rows[2 * static_cast<size_t>(a) + 1]);
        }
      }
    }
    if (want_leverage) {
      if (group.rank == 0) {
        result->leverage.resize(n_);
        result->leverage_stderr.resize(n_);
      }
      GatherOwnRows(rows.data(), 2, [&](int id, const double* row) {
        result->leverage[id] = row[0];
        result->leverage_stderr[id] = row[1];
      });
    }
    if (want_hyper) {
      std::vector<double> sum(stride, 0.0), total(stride, 0.0);
      for (int part = 0; part < kParts; ++part)
        for (size_t t = 0; t < stride; ++t) sum[t] += hyper_parts[part * stride + t];
      MPI_Reduce(sum.data(), total.data(), static_cast<int>(stride), MPI_DOUBLE, MPI_SUM, 0,
                 group.comm);
      if (group.rank == 0) {
        result->log_hyper.resize(num_hyper);
        result->log_hyper_stderr.resize(num_hyper);
        for (int h = 0; h < num_hyper; ++h) {
          FinishTrace(total[h], &total[num_hyper + h], probes, num_hyper, m, &result->log_hyper[h],
                      &result->log_hyper_stderr[h]);
        }
      }
    }
    return true;
  }

  // Factorization::GatherSolution: every rank's rows of alpha, placed on rank 0.
  Eigen::MatrixXd GatherSolution() {
    const int m = m_;
    Eigen::MatrixXd alpha;
    if (TheGroup().rank == 0) alpha.resize(n_, m);
    GatherOwnRows(alpha_.data(), m, [&](int id, const double* row) {
      for (int o = 0; o < m; ++o) alpha(id, o) = row[o];
    });
    return alpha;
  }

  // Collective: every rank's own rows of `own` (`width` values each, row-major) gathered on rank
  // 0, which calls visit(sample id, its row's width values) for each sample.
  template <typename Visit>
  void GatherOwnRows(const double* own, int width, const Visit& visit) const {
    Group& group = TheGroup();
    std::vector<int> counts(group.size), offsets(group.size);
    std::vector<double> all;
    if (group.rank == 0) {
      for (int r = 0; r < group.size; ++r) counts[r] = own_counts_[r] * width;
      offsets = Displacements(counts);
      all.resize(static_cast<size_t>(offsets[group.size - 1]) + counts[group.size - 1]);
    }
    MPI_Gatherv(own, own_ * width, MPI_DOUBLE, all.data(), counts.data(), offsets.data(),
                MPI_DOUBLE, 0, group.comm);
    if (group.rank != 0) return;
    size_t slot = 0;
    for (int r = 0; r < group.size; ++r) {
      for (int a = 0; a < own_counts_[r]; ++a, slot += width)
        visit(point_ids_[point_offsets_[r] + a], &all[slot]);
    }
  }

  // Factorization::ShareInverseDiagonal: rank 0 sends each rank its rows of diag(K^-1).
  void ShareInverseDiagonal(const Eigen::VectorXd* diagonal) {
    const std::vector<double> received =
        ScatterPointValues([diagonal](int id, double* out) { *out = (*diagonal)[id]; }, 1);
    inverse_diagonal_.assign(received.begin(), received.begin() + own_);
  }

  // Factorization::ScoreBlockMoves: every rank scores its own rows (internal::ScoreMoveRow, as
  // the one-process loop does); rank 0 gathers the samples whose gain is below the query's bound.
  void ScoreMoves(const BlockMoveQuery* query, BlockMoves* result) {
    Group& group = TheGroup();
    double numbers[2] = {0.0, 0.0};
    if (group.rank == 0) {
      numbers[0] = query->lambda;
      numbers[1] = query->below;
    }
    MPI_Bcast(numbers, 2, MPI_DOUBLE, 0, group.comm);
    const double lambda = numbers[0], below = numbers[1];
    const int m = m_;
    const double nan = std::numeric_limits<double>::quiet_NaN();
    std::vector<double> gain(own_, nan);
    std::vector<char> passed(own_, 0);
    auto in_s = [this](int j) { return local_leverage_[j] > 0.5; };
    const int threads = internal::ThreadCount(0, 2e4 * own_);
#pragma omp parallel num_threads(threads) if (threads > 1)
    {
      internal::NeighbourScratch scratch;
      std::vector<double> mean(std::max(m, 1));
#pragma omp for schedule(dynamic, 64)
      for (int a = 0; a < own_; ++a) {
        const bool s = in_s(a);
        passed[a] = internal::ScoreMoveRow(
            kernel_, dims_, a, &columns_[pointers_[a]], &base_[pointers_[a]],
            pointers_[a + 1] - pointers_[a], [&](int j) { return in_s(j) != s; },
            [this](int j) { return ids_[j]; },
            [&](int j, int o) { return alpha_[static_cast<size_t>(j) * m + o]; }, m,
            [this](int j) { return Point(j); }, &outputs_[static_cast<size_t>(a) * m],
            &alpha_[static_cast<size_t>(a) * m], inverse_diagonal_[a], s ? lambda : -lambda,
            mean.data(), &scratch, &gain[a]);
      }
    }
    long long screened = 0, all_screened = 0;
    std::vector<int> samples;
    std::vector<double> gains, coordinates;
    for (int a = 0; a < own_; ++a) {
      screened += passed[a];
      if (passed[a] && gain[a] < below) {
        samples.push_back(ids_[a]);
        gains.push_back(gain[a]);
        coordinates.insert(coordinates.end(),
                           local_points_.begin() + static_cast<size_t>(a) * dims_,
                           local_points_.begin() + static_cast<size_t>(a + 1) * dims_);
      }
    }
    MPI_Reduce(&screened, &all_screened, 1, MPI_LONG_LONG, MPI_SUM, 0, group.comm);
    int local = static_cast<int>(samples.size());
    std::vector<int> counts(group.size);
    MPI_Gather(&local, 1, MPI_INT, counts.data(), 1, MPI_INT, 0, group.comm);
    const std::vector<int> offsets = Displacements(counts);
    std::vector<int> all_samples;
    std::vector<double> all_gains;
    if (group.rank == 0) {
      all_samples.resize(offsets[group.size - 1] + counts[group.size - 1]);
      all_gains.resize(all_samples.size());
    }
    MPI_Gatherv(samples.data(), local, MPI_INT, all_samples.data(), counts.data(), offsets.data(),
                MPI_INT, 0, group.comm);
    MPI_Gatherv(gains.data(), local, MPI_DOUBLE, all_gains.data(), counts.data(), offsets.data(),
                MPI_DOUBLE, 0, group.comm);
    std::vector<int> coordinate_counts = counts, coordinate_offsets = offsets;
    for (size_t r = 0; r < counts.size(); ++r) {
      coordinate_counts[r] *= dims_;
      coordinate_offsets[r] *= dims_;
    }
    std::vector<double> all_coordinates(all_samples.size() * static_cast<size_t>(dims_));
    MPI_Gatherv(coordinates.data(), local * dims_, MPI_DOUBLE, all_coordinates.data(),
                coordinate_counts.data(), coordinate_offsets.data(), MPI_DOUBLE, 0, group.comm);
    if (group.rank != 0) return;
    std::vector<size_t> order(all_samples.size());
    for (size_t t = 0; t < order.size(); ++t) order[t] = t;
    std::sort(order.begin(), order.end(),
              [&all_samples](size_t p, size_t q) { return all_samples[p] < all_samples[q]; });
    result->samples.resize(order.size());
    result->gains.resize(static_cast<Eigen::Index>(order.size()));
    result->coordinates.resize(static_cast<Eigen::Index>(order.size()), dims_);
    for (size_t t = 0; t < order.size(); ++t) {
      result->samples[t] = all_samples[order[t]];
      result->gains[static_cast<Eigen::Index>(t)] = all_gains[order[t]];
      for (int c = 0; c < dims_; ++c)
        result->coordinates(static_cast<Eigen::Index>(t), c) =
            all_coordinates[order[t] * static_cast<size_t>(dims_) + c];
    }
    result->screened = all_screened;
  }

  // This rank's rows' neighbour lists (pointers_, columns_): the local points strictly inside the
  // support in the kernel's scaled coordinates, the test of NeighbourPattern, in sample order.
  void FindNeighbours() {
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

  // The pattern of K's lower triangle, gathered from the ranks' entries onto rank 0 (for MUMPS's
  // entries of the inverse, which are asked for there).
  SparseMatrix GatherLowerPattern() {
    Group& group = TheGroup();
    const MPI_Datatype index_type = sizeof(MUMPS_INT) == 8 ? MPI_INT64_T : MPI_INT;
    int local = static_cast<int>(rows_.size());
    std::vector<int> counts(group.size);
    MPI_Gather(&local, 1, MPI_INT, counts.data(), 1, MPI_INT, 0, group.comm);
    const std::vector<int> offsets = Displacements(counts);
    std::vector<MUMPS_INT> rows, cols;
    if (group.rank == 0) {
      rows.resize(offsets[group.size - 1] + counts[group.size - 1]);
      cols.resize(rows.size());
    }
    MPI_Gatherv(rows_.data(), local, index_type, rows.data(), counts.data(), offsets.data(),
                index_type, 0, group.comm);
    MPI_Gatherv(cols_.data(), local, index_type, cols.data(), counts.data(), offsets.data(),
                index_type, 0, group.comm);
    SparseMatrix pattern;
    if (group.rank != 0) return pattern;
    std::vector<Eigen::Triplet<double>> entries;
    entries.reserve(rows.size());
    for (size_t k = 0; k < rows.size(); ++k)
      entries.emplace_back(static_cast<int>(rows[k]) - 1, static_cast<int>(cols[k]) - 1, 0.0);
    pattern.resize(id_.n, id_.n);
    pattern.setFromTriplets(entries.begin(), entries.end());
    pattern.makeCompressed();
    return pattern;
  }

  // MUMPS's analysis (JOB = 1) of this rank's entries rows_, cols_.
  void AnalyseEntries() {
    id_.nnz_loc = static_cast<MUMPS_INT8>(rows_.size());
    id_.irn_loc = rows_.data();
    id_.jcn_loc = cols_.data();
    id_.a_loc = values_.data();
    id_.job = kJobAnalyse;
    dmumps_c(&id_);
  }

  // visit(a, e) for every entry e of own row a that MUMPS holds (column <= row), in MUMPS's order.
  template <typename Visit>
  void ForEachLowerEntry(const Visit& visit) const {
    for (int a = 0; a < own_; ++a)
      for (int e = pointers_[a]; e < pointers_[a + 1]; ++e)
        if (ids_[columns_[e]] <= ids_[a]) visit(a, e);
  }

  // Rank 0 broadcasts the kernel; when it changed every rank recomputes k(x_i, x_j) of its rows'
  // entries. Returns the noise w2 (sent every time: the flip search's noise stages change it
  // alone).
  double ShareKernel(const Kernel* kernel, bool changed) {
    if (ReceiveKernel(kernel, changed)) ComputeBase();
    return kernel_.noise_variance();
  }

  // The broadcast of ShareKernel: kernel_ becomes rank 0's kernel. Returns whether it changed.
  bool ReceiveKernel(const Kernel* kernel, bool changed) {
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
      kernel_ = Kernel::Of(static_cast<KernelType>(flags[0]), numbers[0], numbers[1], numbers[2],
                           flags[1]);
      kernel_.set_input_scales(std::vector<double>(numbers.begin() + 3, numbers.end()));
    }
    kernel_.set_noise_variance(numbers[2]);
    return flags[2] != 0;
  }

  // k(x_i, x_j) of every entry of this rank's rows under kernel_.
  void ComputeBase() {
    for (int a = 0; a < own_; ++a)
      for (int e = pointers_[a]; e < pointers_[a + 1]; ++e)
        base_[e] = kernel_.Evaluate(Point(a), Point(columns_[e]), dims_);
  }

  const double* Point(int local) const {
    return local_points_.data() + static_cast<size_t>(local) * dims_;
  }

  // Rank 0 sends each rank the values[] of its points (own rows, then halo), `width` per point.
  std::vector<double> ScatterPointValues(const std::function<void(int id, double* out)>& values,
                                         int width) {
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

  // One factorisation of K assembled on the ranks: the kernel (see ShareKernel), the modulation
  // and the jitter, and each rank's leverages (n plus the halo values instead of K's non-zeros).
  // The order of operations is KernelMatrix::AssembleSparse's, then the jitter.
  void FactorizeKernel(const Kernel* kernel, Modulation modulation, const Eigen::VectorXd* leverage,
                       double added, bool kernel_changed, int icntl14) {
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
      double& value = values_[slot++];
      value = table.Value(a, columns_[e]) * base_[e];
      if (columns_[e] == a) {
        value += noise;
        diagonal_[a] = value;
        if (jitter != 0.0) value += jitter;
      }
    });
    id_.a_loc = values_.data();
    Icntl(id_, 14) = icntl14;
    id_.job = kJobFactorize;
    dmumps_c(&id_);
  }

  // Factorization::ConditionOnNeighbours: every rank conditions its own rows on their neighbours
  // (internal::ConditionRow, as the one-process loop does), from the blocks, targets and weights
  // rank 0 sends for its points; rank 0 gathers mean, explained and prior per row.
  void Conditionals(const NeighbourQuery* query, const Kernel* kernel, bool kernel_changed,
                    NeighbourConditionals* result) {
    Group& group = TheGroup();
    // m, explained, leave_out, max_given, weights_are_outputs, residual
    int header[6] = {0, 0, 0, 0, 0, 0};
    if (group.rank == 0) {
      header[0] = query->weights_are_outputs ? m_ : static_cast<int>(query->weights.cols());
      header[1] = query->want_explained || query->leave_out > 0 ? 1 : 0;
      header[2] = query->leave_out;
      header[3] = query->max_given;
      header[4] = query->weights_are_outputs ? 1 : 0;
      header[5] = query->residual ? 1 : 0;
    }
    MPI_Bcast(header, 6, MPI_INT, 0, group.comm);
    const int m = header[0];
    const bool want_explained = header[1] != 0;
    const bool from_outputs = header[4] != 0, residual = header[5] != 0;
    const double noise = ShareKernel(kernel, kernel_changed);
    const int sent = from_outputs ? 0 : m;
    const int width = sent + 2;  // in: block, target, weights (unless they are Y)
    const std::vector<double> in = ScatterPointValues(
        [&](int id, double* out) {
          out[0] = query->block[id];
          out[1] = query->target[id];
          for (int o = 0; o < sent; ++o) out[2 + o] = query->weights(id, o);
        },
        width);
    // Y of the own rows is here since ShareOutputs; the halo's comes from its owners.
    std::vector<double> outputs;
    if (from_outputs) {
      outputs.assign(ids_.size() * static_cast<size_t>(m), 0.0);
      std::copy(outputs_.begin(), outputs_.end(), outputs.begin());
      ShareHalo(&outputs, m);
    }
    const int out_width = m + 2;  // out: mean (or residual), explained, prior
    std::vector<double> out(static_cast<size_t>(own_) * out_width, 0.0);
    const int threads = internal::ThreadCount(0, 2e4 * own_);
#pragma omp parallel num_threads(threads) if (threads > 1)
    {
      internal::NeighbourScratch scratch;
#pragma omp for schedule(dynamic, 64)
      for (int a = 0; a < own_; ++a) {
        const double goal = in[static_cast<size_t>(a) * width + 1];
        if (goal < 0.0) continue;
        double* row = &out[static_cast<size_t>(a) * out_width];
        internal::ConditionRow(
            kernel_, dims_, noise, header[2], header[3], a, &columns_[pointers_[a]],
            &base_[pointers_[a]], pointers_[a + 1] - pointers_[a],
            [&](int j) { return in[static_cast<size_t>(j) * width] == goal; },
            [this](int j) { return ids_[j]; },
            [&](int j, int o) {
              return from_outputs ? outputs[static_cast<size_t>(j) * m + o]
                                  : in[static_cast<size_t>(j) * width + 2 + o];
            },
            m, [this](int j) { return Point(j); }, row, row + m + 1,
            want_explained ? row + m : nullptr, &scratch);
        if (residual)
          for (int o = 0; o < m; ++o) row[o] = outputs_[static_cast<size_t>(a) * m + o] - row[o];
      }
    }
    if (group.rank == 0) {
      const int n = id_.n;
      result->mean = Eigen::MatrixXd::Zero(n, m);
      result->prior = Eigen::VectorXd::Zero(n);
      result->explained = Eigen::VectorXd::Zero(want_explained ? n : 0);
    }
    GatherOwnRows(out.data(), out_width, [&](int id, const double* row) {
      for (int o = 0; o < m; ++o) result->mean(id, o) = row[o];
      if (want_explained) result->explained[id] = row[m];
      result->prior[id] = row[m + 1];
    });
  }

  long long halo_points() const { return halo_points_; }
  int rank_colours() const { return rank_colours_; }  // of the last ColourRows
  std::vector<int> row_ranks() const {
    std::vector<int> owner(point_ids_.empty() ? 0 : n_, -1);
    for (size_t r = 0; r < own_counts_.size(); ++r)
      for (int a = 0; a < own_counts_[r]; ++a)
        owner[point_ids_[point_offsets_[r] + a]] = static_cast<int>(r);
    return owner;
  }

  // One solve with distributed right-hand sides (ICNTL(20) = 10): this rank's `local` rows
  // (rhs_rows, 1-based) of `nrhs` columns in rhs, column-major with leading dimension
  // max(local, 1). MUMPS leaves the solution distributed (ICNTL(21) = 1) over the INFO(23) rows
  // this rank eliminated: *rows (1-based) and *solution (column-major, leading dimension
  // max(INFO(23), 1)). False (on every rank: INFOG is global) when MUMPS failed.
  bool SolveDistributed(std::vector<MUMPS_INT>* rhs_rows, std::vector<double>* rhs, int local,
                        int nrhs, std::vector<MUMPS_INT>* rows, std::vector<double>* solution) {
    const int solution_leading = std::max(id_.info[22], 1);  // INFO(23)
    rows->assign(solution_leading, 0);
    solution->assign(static_cast<size_t>(solution_leading) * std::max(nrhs, 1), 0.0);
    id_.nrhs = nrhs;
    id_.nloc_rhs = local;
    id_.lrhs_loc = std::max(local, 1);
    id_.irhs_loc = rhs_rows->data();
    id_.rhs_loc = rhs->data();
    id_.lsol_loc = solution_leading;
    id_.isol_loc = rows->data();
    id_.sol_loc = solution->data();
    Icntl(id_, 20) = 10;
    Icntl(id_, 21) = 1;
    id_.job = kJobSolve;
    dmumps_c(&id_);
    Icntl(id_, 20) = 0;
    Icntl(id_, 21) = 0;
    id_.irhs_loc = nullptr;
    id_.rhs_loc = nullptr;
    id_.isol_loc = nullptr;
    id_.sol_loc = nullptr;
    return Infog(id_, 1) >= 0;
  }

  // Probing (Factorization::ProbeDiagonal), set up once per call: every rank learns n, the number
  // of colours and the block width, and receives the colours and signs of its own rows, packed as
  // 2 colour + (sign < 0); or, with `from_ranks`, takes those ColourRows left.
  void ProbeSetup(const std::vector<int>* colour, const Eigen::VectorXd* sign, int colours,
                  int block, bool on_rows, bool from_ranks) {
    Group& group = TheGroup();
    int sizes[5] = {0, colours, block, on_rows ? 1 : 0, from_ranks ? 1 : 0};
    std::vector<int> packed, counts, offsets;
    if (group.rank == 0 && !from_ranks) {
      sizes[0] = static_cast<int>(colour->size());
      packed.resize(colour->size());
      for (size_t i = 0; i < colour->size(); ++i)
        packed[i] = 2 * (*colour)[i] + ((*sign)[static_cast<Eigen::Index>(i)] < 0.0 ? 1 : 0);
    }
    MPI_Bcast(sizes, 5, MPI_INT, 0, group.comm);
    probe_block_ = sizes[2];
    probe_on_rows_ = sizes[3] != 0;
    if (probe_on_rows_) inverse_diagonal_.assign(own_, std::numeric_limits<double>::quiet_NaN());
    if (sizes[4] != 0) {
      probe_n_ = n_;
      probe_colours_ = rank_colours_;
      probe_code_ = rank_code_;
      return;
    }
    probe_n_ = sizes[0];
    probe_colours_ = sizes[1];
    RowBlocks(probe_n_, 1, &counts, &offsets);
    probe_code_.resize(counts[group.rank]);
    MPI_Scatterv(packed.data(), counts.data(), offsets.data(), MPI_INT, probe_code_.data(),
                 counts[group.rank], MPI_INT, 0, group.comm);
  }

  // MumpsCholesky::row_colours: the codes ColourRows left, gathered in sample order on rank 0.
  std::vector<int> GatherRowColours() {
    Group& group = TheGroup();
    std::vector<int> counts, offsets, all;
    RowBlocks(n_, 1, &counts, &offsets);
    if (group.rank == 0) all.resize(n_);
    MPI_Gatherv(rank_code_.data(), static_cast<int>(rank_code_.size()), MPI_INT, all.data(),
                counts.data(), offsets.data(), MPI_INT, 0, group.comm);
    for (int& code : all) code >>= 1;
    return all;
  }

  // Factorization::NeighbourMedians: every rank finds its own points' nearest exactly, a block of
  // points at a time: the k-th distance among its own points (a k-d tree) bounds the search, and
  // only the ranks whose bounding boxes lie within it are asked (they answer with their points
  // within it, values and flags attached). Every point within the bound is kept, so that ties at
  // the k-th distance go to the lower sample as in one process. Rank 0 gathers one number a row.
  void NeighbourMedians(const NeighbourMedianQuery* query, Eigen::VectorXd* medians) {
    Group& group = TheGroup();
    int k = group.rank == 0 ? query->k : 0;
    MPI_Bcast(&k, 1, MPI_INT, 0, group.comm);
    const std::vector<double> in = ScatterPointValues(
        [query](int id, double* out) {
          out[0] = query->values[id];
          out[1] = query->flags[id];
        },
        2);
    const int d = dims_;
    const int wanted = static_cast<int>(std::min<long long>(k, static_cast<long long>(n_) - 1));
    Eigen::MatrixXd own(own_, d);
    std::vector<double> box(2 * static_cast<size_t>(d));
    for (int c = 0; c < d; ++c) {
      box[c] = std::numeric_limits<double>::infinity();
      box[d + c] = -std::numeric_limits<double>::infinity();
    }
    for (int a = 0; a < own_; ++a)
      for (int c = 0; c < d; ++c) {
        own(a, c) = Point(a)[c];
        box[c] = std::min(box[c], own(a, c));
        box[d + c] = std::max(box[d + c], own(a, c));
      }
    std::vector<double> boxes(box.size() * group.size);
    MPI_Allgather(box.data(), 2 * d, MPI_DOUBLE, boxes.data(), 2 * d, MPI_DOUBLE, group.comm);
    const std::unique_ptr<RadiusSearch> search =
        own_ > 0 ? std::make_unique<RadiusSearch>(own) : nullptr;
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
      if (own_ == 0) return;
      const Eigen::Map<const Eigen::RowVectorXd> row(point, d);
      const double radius = std::isinf(bound) ? bound : std::sqrt(bound) * (1.0 + 1e-9) + 1e-300;
      const SparseMatrix near = search->Cross(Eigen::MatrixXd(row), radius, 1);
      for (SparseMatrix::InnerIterator it(near, 0); it; ++it) {
        const int b = static_cast<int>(it.row());
        const double distance = squared(point, Point(b));
        if (b != self && distance <= bound)
          found->push_back({distance, ids_[b], in[2 * static_cast<size_t>(b)],
                            in[2 * static_cast<size_t>(b) + 1]});
      }
    };
    constexpr int kBlock = 1 << 14;
    int blocks = (own_ + kBlock - 1) / kBlock;
    MPI_Allreduce(MPI_IN_PLACE, &blocks, 1, MPI_INT, MPI_MAX, group.comm);
    std::vector<double> out(static_cast<size_t>(own_), std::numeric_limits<double>::quiet_NaN());
    const int local_k = std::max(0, std::min(wanted, own_ - 1));
    const int threads = internal::ThreadCount(0, 2e4 * own_);
    for (int block = 0; block < blocks; ++block) {
      const int begin = std::min(own_, block * kBlock);
      const int count = std::min(kBlock, own_ - begin);
      std::vector<std::vector<Candidate>> found(count);
      std::vector<double> bound(count, std::numeric_limits<double>::infinity());
      const Eigen::MatrixXi nearest = count > 0 && local_k > 0
                                          ? search->Nearest(begin, count, local_k, threads)
                                          : Eigen::MatrixXi(count, 0);
#pragma omp parallel for schedule(dynamic, 64) num_threads(threads) if (threads > 1)
      for (int r = 0; r < count; ++r) {
        const int a = begin + r;
        if (local_k == wanted && wanted > 0)
          bound[r] = squared(Point(a), Point(nearest(r, local_k - 1)));
        within(Point(a), bound[r], a, &found[r]);
      }
      // The ranks whose boxes lie within a point's bound answer for it.
      std::vector<int> destination;
      std::vector<double> asked;
      for (int r = 0; r < count; ++r) {
        const double* point = Point(begin + r);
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
        out[begin + r] = internal::FlaggedNeighbourMedian(
            static_cast<int>(keep), [&](int p) { return candidates[p].flag > 0.5; },
            [&](int p) { return candidates[p].value; }, &scratch);
      }
    }
    if (group.rank == 0) medians->resize(n_);
    GatherOwnRows(out.data(), 1, [&](int id, const double* row) { (*medians)[id] = *row; });
  }

  // Factorization::ColourRows: the ranks colour their own rows between them
  // (rank_colouring.h) under the kernel of the last factorisation, draw each row's sign
  // (probe_signs.h) and leave the codes, 2 colour + (sign < 0), with the rows' directory ranks,
  // where ProbeBlock reads them. Rank 0 learns the number of colours.
  int ColourRows(double distance, std::uint64_t seed) {
    Group& group = TheGroup();
    unsigned long long seed_bits = seed;
    MPI_Bcast(&distance, 1, MPI_DOUBLE, 0, group.comm);
    MPI_Bcast(&seed_bits, 1, MPI_UNSIGNED_LONG_LONG, 0, group.comm);
    internal::RankPoints own;
    own.ids.assign(ids_.begin(), ids_.begin() + own_);
    own.coordinates.assign(local_points_.begin(),
                           local_points_.begin() + static_cast<size_t>(own_) * dims_);
    const std::vector<int> colour =
        internal::ColourAcrossRanks(group.comm, kernel_, dims_, own, distance, &rank_colours_);
    std::vector<int> destination(own_), items(2 * static_cast<size_t>(own_));
    for (int a = 0; a < own_; ++a) {
      destination[a] = RowOwner(n_, ids_[a]);
      items[2 * a] = ids_[a];
      items[2 * a + 1] = 2 * colour[a] + (internal::RowSign(seed_bits, ids_[a]) < 0.0 ? 1 : 0);
    }
    const std::vector<int> received = SendToRanks(destination, items, 2);
    const int begin = RowBegin(n_, group.rank);
    rank_code_.assign(RowBegin(n_, group.rank + 1) - begin, 0);
    for (size_t t = 0; t < received.size(); t += 2)
      rank_code_[received[t] - begin] = received[t + 1];
    return rank_colours_;
  }

  // One probe block, colours [first, first + width): each rank builds the probes of its own rows
  // (distributed right-hand sides, ICNTL(20) = 10) and MUMPS leaves the solution distributed
  // (ICNTL(21) = 1) over the rows each rank eliminated (ISOL_loc, known only after the solve).
  // Each rank asks the owners of its solution rows for their colour and sign, keeps the one entry
  // per row that probing needs, and rank 0 gathers them into (*diagonal). No rank ever holds more
  // than its own rows of a block. False (on every rank) when MUMPS failed: INFOG is global.
  bool ProbeBlock(int first, Eigen::VectorXd* diagonal) {
    Group& group = TheGroup();
    const int n = probe_n_;
    const int width = std::min(probe_block_, probe_colours_ - first);
    const int begin = RowBegin(n, group.rank);
    const int local = static_cast<int>(probe_code_.size());
    std::vector<MUMPS_INT> rhs_rows(std::max(local, 1));
    std::vector<double> rhs(static_cast<size_t>(std::max(local, 1)) * width, 0.0);
    for (int k = 0; k < local; ++k) {
      rhs_rows[k] = begin + k + 1;
      const int c = (probe_code_[k] >> 1) - first;
      if (c >= 0 && c < width)
        rhs[static_cast<size_t>(c) * local + k] = (probe_code_[k] & 1) != 0 ? -1.0 : 1.0;
    }
    std::vector<MUMPS_INT> rows;
    std::vector<double> solution;
    const bool solved = SolveDistributed(&rhs_rows, &rhs, local, width, &rows, &solution);
    rhs = std::vector<double>();
    if (!solved) return false;
    const int solution_rows = id_.info[22];

    // Ask each owner for the codes of the solution rows it holds, in owner order.
    std::vector<int> ask_counts(group.size, 0);
    std::vector<int> owner(solution_rows);
    for (int k = 0; k < solution_rows; ++k) ++ask_counts[owner[k] = RowOwner(n, rows[k] - 1)];
    const std::vector<int> ask_offsets = Displacements(ask_counts);
    std::vector<int> asked(solution_rows), slot(solution_rows);
    std::vector<int> fill = ask_offsets;
    for (int k = 0; k < solution_rows; ++k) {
      slot[k] = fill[owner[k]]++;
      asked[slot[k]] = static_cast<int>(rows[k]) - 1;
    }
    std::vector<int> told_counts(group.size);
    MPI_Alltoall(ask_counts.data(), 1, MPI_INT, told_counts.data(), 1, MPI_INT, group.comm);
    const std::vector<int> told_offsets = Displacements(told_counts);
    std::vector<int> wanted(told_offsets[group.size - 1] + told_counts[group.size - 1]);
    MPI_Alltoallv(asked.data(), ask_counts.data(), ask_offsets.data(), MPI_INT, wanted.data(),
                  told_counts.data(), told_offsets.data(), MPI_INT, group.comm);
    for (int& row : wanted) row = probe_code_[row - begin];
    std::vector<int> codes(solution_rows);
    MPI_Alltoallv(wanted.data(), told_counts.data(), told_offsets.data(), MPI_INT, codes.data(),
                  ask_counts.data(), ask_offsets.data(), MPI_INT, group.comm);

    std::vector<int> kept_rows;
    std::vector<double> kept_values;
    for (int k = 0; k < solution_rows; ++k) {
      const int code = codes[slot[k]];
      const int c = (code >> 1) - first;
      if (c < 0 || c >= width) continue;
      kept_rows.push_back(static_cast<int>(rows[k]) - 1);
      const double value = solution[static_cast<size_t>(c) * solution_rows + k];
      kept_values.push_back((code & 1) != 0 ? -value : value);
    }
    if (probe_on_rows_) {
      RouteToOwners(kept_rows, kept_values, 1, &inverse_diagonal_);
      if (first + width < probe_colours_) return true;
      // The last block: every row has its estimate, floored at 1 / K_ii ((K^-1)_ii >= 1 / K_ii,
      // the Schur complement of K_ii being at most K_ii), as MarginalLikelihood floors its own.
      int missing = 0, all_missing = 0;
      for (int a = 0; a < own_; ++a) {
        if (std::isnan(inverse_diagonal_[a])) ++missing;
        inverse_diagonal_[a] = std::max(inverse_diagonal_[a], 1.0 / diagonal_[a]);
      }
      MPI_Allreduce(&missing, &all_missing, 1, MPI_INT, MPI_SUM, group.comm);
      return all_missing == 0;
    }
    int kept = static_cast<int>(kept_rows.size());
    std::vector<int> kept_counts(group.size);
    MPI_Gather(&kept, 1, MPI_INT, kept_counts.data(), 1, MPI_INT, 0, group.comm);
    const std::vector<int> kept_offsets = Displacements(kept_counts);
    std::vector<int> all_rows;
    std::vector<double> all_values;
    if (group.rank == 0) {
      const int total = kept_offsets[group.size - 1] + kept_counts[group.size - 1];
      all_rows.resize(total);
      all_values.resize(total);
    }
    MPI_Gatherv(kept_rows.data(), kept, MPI_INT, all_rows.data(), kept_counts.data(),
                kept_offsets.data(), MPI_INT, 0, group.comm);
    MPI_Gatherv(kept_values.data(), kept, MPI_DOUBLE, all_values.data(), kept_counts.data(),
                kept_offsets.data(), MPI_DOUBLE, 0, group.comm);
    for (size_t k = 0; k < all_rows.size(); ++k) (*diagonal)[all_rows[k]] = all_values[k];
    return true;
  }

  // Entries of the inverse (ICNTL(30) = 1) at the 1-based column pointers / rows given on rank 0;
  // MUMPS writes them into values and may reorder the arrays, which the caller reads back.
  void Inverse(std::vector<MUMPS_INT>* pointers, std::vector<MUMPS_INT>* rows,
               std::vector<double>* values) {
    if (TheGroup().rank == 0) {
      id_.nrhs = id_.n;  // the users' guide: NRHS = N when entries of the inverse are asked for
      id_.lrhs = id_.n;
      id_.nz_rhs = static_cast<MUMPS_INT>(rows->size());
      id_.irhs_ptr = pointers->data();
      id_.irhs_sparse = rows->data();
      id_.rhs_sparse = values->data();
    }
    Icntl(id_, 30) = 1;
    id_.job = kJobSolve;
    dmumps_c(&id_);
    Icntl(id_, 30) = 0;
    id_.irhs_ptr = nullptr;
    id_.irhs_sparse = nullptr;
    id_.rhs_sparse = nullptr;
  }

 private:
  DMUMPS_STRUC_C id_{};
  bool initialized_ = false;
  std::vector<MUMPS_INT> rows_, cols_;  // this rank's entries, 1-based
  std::vector<double> values_;
  std::vector<int> order_;             // rank 0: storage index of K for each slot sent
  std::vector<int> counts_, offsets_;  // rank 0: slots per rank
  // Assembly on the ranks: this rank's points (own_ rows first, then the halo) with their sample
  // ids, coordinates (row-major) and leverages; its rows' neighbour lists (CSR over local
  // indices, both triangles) and k(x_i, x_j) of each entry under the last kernel.
  int own_ = 0;
  std::vector<int> ids_, pointers_, columns_;
  std::vector<double> local_points_, base_;
  // Y of the own rows of samples read on the ranks (AnalyseKernel with a RankSamples handle),
  // block_width_ per row; empty otherwise.
  std::vector<double> block_outputs_;
  int block_width_ = 0;
  Modulation modulation_ = Modulation::kSmooth;  // of the last FactorizeKernel
  Eigen::VectorXd local_leverage_;
  Kernel kernel_ = Kernel::Wendland(1.0, 1.0, 0.0);  // replaced by the first ShareKernel
  int dims_ = 0;
  // rank 0: each rank's points (own rows first) and how many of them are its rows
  std::vector<int> point_ids_, point_counts_, point_offsets_, own_counts_;
  long long halo_points_ = 0;  // rank 0
  int probe_n_ = 0, probe_colours_ = 0, probe_block_ = 1;
  std::vector<int> probe_code_;  // this rank's rows: 2 colour + (sign < 0)
  std::vector<int> rank_code_;   // the same, from ColourRows
  int rank_colours_ = 0;
  bool probe_on_rows_ = false;  // the estimates go to their rows' owners, not to rank 0
  // Per-sample state of the flip rounds (Factorization::ShareOutputs and the rest): n on every
  // rank; the directory (BuildDirectory) and the halo exchange (PlanHaloExchange); the outputs
  // and diag(K^-1) of the own rows, alpha of every local point (m_ per row, row-major), and K_ii
  // (without jitter) of the own rows at the last FactorizeKernel.
  int n_ = 0;
  std::vector<int> directory_rank_, directory_row_;
  std::vector<int> send_rows_, send_counts_, send_offsets_;
  std::vector<int> receive_slots_, receive_counts_, receive_offsets_;
  int m_ = 0;
  std::vector<double> outputs_, alpha_, inverse_diagonal_, diagonal_;
};

int OrderingCode(MumpsCholesky::Ordering ordering) {
  switch (ordering) {
    case MumpsCholesky::Ordering::kAmd:
      return 0;
    case MumpsCholesky::Ordering::kAuto:
      return 7;
    case MumpsCholesky::Ordering::kPtScotch:
      return kParallelCode;
    default:
      return 5;
  }
}

// What the last analysis used: INFOG(32) = 2 after a parallel one, whose tool INFOG(7) names
// (1 PT-Scotch, 2 ParMETIS); otherwise the sequential ordering of INFOG(7).
std::string UsedOrdering(const DMUMPS_STRUC_C& id) {
  if (Infog(id, 32) == 2) return Infog(id, 7) == 2 ? "parmetis" : "pt-scotch";
  return OrderingName(Infog(id, 7));
}

// What k(x_i, x_j) depends on (not the noise): the ranks recompute their entries when it changes.
std::vector<double> BaseKernelDescription(const Kernel& kernel) {
  std::vector<double> description = {
      static_cast<double>(kernel.type()), static_cast<double>(kernel.smoothness()),
      kernel.signal_variance(), kernel.length_scale2(), kernel.support_radius()};
  description.insert(description.end(), kernel.input_scales().begin(), kernel.input_scales().end());
  return description;
}

// Enlarging MUMPS's workspace estimate (ICNTL(14), percent) after INFOG(1) = -8 or -9.
constexpr int kWorkspacePercent = 30;
constexpr int kWorkspaceRetries = 3;

}  // namespace

struct MumpsCholesky::Impl {
  int instance = 0;
  std::unique_ptr<Instance> mumps;
  FactorizationStats stats;
  int n = 0;             // samples of the analysis
  SparseMatrix pattern;  // AnalysePattern's lower triangle (its values are not used)
  bool factorized = false;
  double log_determinant = 0.0;
  int workspace_percent = kWorkspacePercent;
  bool kernel_rows = false;  // analysed by AnalyseKernel: K is assembled on the ranks
  bool on_ranks = false;     // from the ranks' blocks (AnalyseKernelOnRanks)
  // What the ranks' rows hold (Factorization::ShareOutputs and the rest): Y since the analysis,
  // alpha and diag(K^-1) of the current factorisation.
  bool outputs_shared = false, solved_shared = false, diagonal_shared = false;
  bool rows_coloured = false;       // ColourRows since the last analysis
  std::vector<double> sent_kernel;  // what the ranks' k(x_i, x_j) were computed with

  // One numeric factorisation: step(ICNTL(14)) announces and runs it; retried with a larger
  // workspace after INFOG(1) = -8 or -9; then INFOG(12) and the determinant.
  bool FactorizeWith(const std::function<void(int percent)>& step, std::string* error);

  void Announce(int step, int argument = 0) const {
    int header[3] = {step, instance, argument};
    BroadcastHeader(header);
  }
};

MumpsCholesky::MumpsCholesky() : MumpsCholesky(Ordering::kMetis) {}

MumpsCholesky::MumpsCholesky(Ordering ordering) : impl_(std::make_unique<Impl>()) {
  if (EnsureMpi(nullptr, nullptr)) std::atexit(FinalizeAtExit);
  Group& group = TheGroup();
  if (group.rank != 0) {
    throw std::logic_error(
        "MumpsCholesky is driven from rank 0; ranks > 0 run MpiSession::ServeWorkers");
  }
  impl_->instance = group.next_instance++;
  impl_->Announce(kCreate, OrderingCode(ordering));
  impl_->mumps = std::make_unique<Instance>(OrderingCode(ordering));
}

MumpsCholesky::~MumpsCholesky() {
  impl_->Announce(kDestroy);
  impl_->mumps.reset();
}

int MumpsCholesky::ranks() const { return TheGroup().size; }

bool MumpsCholesky::AnalysePattern(const SparseMatrix& lower, std::string* error) {
  Impl& impl = *impl_;
  impl.factorized = false;
  if (lower.rows() != lower.cols() || !lower.isCompressed()) {
    if (error) *error = "MumpsCholesky: the matrix is not square and compressed";
    return false;
  }
  if (!impl.mumps->initialized()) {
    if (error) *error = MumpsError("initialisation", impl.mumps->id());
    return false;
  }
  impl.kernel_rows = false;
  impl.rows_coloured = false;
  impl.Announce(kAnalyse);
  impl.mumps->Analyse(&lower);
  if (Infog(impl.mumps->id(), 1) < 0) {
    impl.pattern.resize(0, 0);
    if (error) *error = MumpsError("analysis", impl.mumps->id());
    return false;
  }
  impl.pattern = lower;
  impl.n = static_cast<int>(lower.rows());
  ++impl.stats.analyses;
  impl.stats.ordering = UsedOrdering(impl.mumps->id());
  return true;
}

bool MumpsCholesky::Factorize(const SparseMatrix& lower, std::string* error) {
  Impl& impl = *impl_;
  impl.factorized = false;
  if (impl.kernel_rows) {
    if (error) *error = "MumpsCholesky: analysed by AnalyseKernel; factorise with FactorizeKernel";
    return false;
  }
  if (impl.pattern.rows() == 0 && lower.rows() != 0) {
    if (error) *error = "MumpsCholesky: Factorize called before a successful AnalysePattern";
    return false;
  }
  const SparseMatrix& p = impl.pattern;
  if (lower.rows() != p.rows() || lower.nonZeros() != p.nonZeros() || !lower.isCompressed() ||
      !std::equal(p.outerIndexPtr(), p.outerIndexPtr() + p.cols() + 1, lower.outerIndexPtr()) ||
      !std::equal(p.innerIndexPtr(), p.innerIndexPtr() + p.nonZeros(), lower.innerIndexPtr())) {
    if (error)
      *error = "MumpsCholesky: the pattern differs from the analysed one (call AnalysePattern)";
    return false;
  }
  return impl.FactorizeWith(
      [&](int percent) {
        impl.Announce(kFactorize, percent);
        impl.mumps->Factorize(&lower, percent);
      },
      error);
}

bool MumpsCholesky::Impl::FactorizeWith(const std::function<void(int percent)>& step,
                                        std::string* error) {
  factorized = false;
  const DMUMPS_STRUC_C& id = mumps->id();
  for (int attempt = 0;; ++attempt) {
    step(workspace_percent);
    const int status = Infog(id, 1);
    if ((status == -8 || status == -9) && attempt < kWorkspaceRetries) {
      workspace_percent *= 2;
      continue;
    }
    if (status < 0) {
      if (error) *error = MumpsError("numeric factorisation", id);
      return false;
    }
    break;
  }
  ++stats.factorizations;
  // SYM = 1 does not stop at a negative pivot: it counts them in INFOG(12) (outside the ScaLAPACK
  // root, where one is error -40) and goes on, so an indefinite K must be caught here. det K =
  // RINFOG(12) 2^INFOG(34).
  const double mantissa = Rinfog(id, 12);
  if (Infog(id, 12) > 0 || !(mantissa > 0.0)) {
    if (error) {
      std::ostringstream s;
      s << "kernel matrix is not positive definite (MUMPS: INFOG(12) = " << Infog(id, 12)
        << " negative pivots, determinant mantissa RINFOG(12) = " << mantissa
        << ", INFOG(1) = " << Infog(id, 1) << ", INFOG(2) = " << Infog(id, 2) << ")";
      *error = s.str();
    }
    return false;
  }
  log_determinant = std::log(mantissa) + Infog(id, 34) * std::log(2.0);
  // INFOG(29): entries of the factors over all ranks; a negative value counts millions.
  const long long entries = Infog(id, 29);
  stats.nnz_factor = entries >= 0 ? entries : -entries * 1000000LL;
  stats.flops = Rinfog(id, 3);
  stats.largest_front = Infog(id, 11);
  factorized = true;
  return true;
}

bool MumpsCholesky::AnalyseKernel(const Kernel& kernel, const Eigen::MatrixXd& points,
                                  std::string* error) {
  return AnalyseKernelFrom(kernel, static_cast<int>(points.rows()), static_cast<int>(points.cols()),
                           &points, 0, error);
}

bool MumpsCholesky::AnalyseKernelOnRanks(const Kernel& kernel, const RankSamples& samples,
                                         std::string* error) {
  if (samples.handle == 0 || samples.n > std::numeric_limits<int>::max() / 2) {
    if (error) *error = "MumpsCholesky: AnalyseKernelOnRanks needs samples read on the ranks";
    return false;
  }
  return AnalyseKernelFrom(kernel, static_cast<int>(samples.n), samples.dims, nullptr,
                           samples.handle, error);
}

bool MumpsCholesky::AnalyseKernelFrom(const Kernel& kernel, int n, int dims,
                                      const Eigen::MatrixXd* points, int samples,
                                      std::string* error) {
  Impl& impl = *impl_;
  impl.factorized = false;
  impl.kernel_rows = false;
  impl.rows_coloured = false;
  impl.outputs_shared = impl.solved_shared = impl.diagonal_shared = false;
  impl.sent_kernel.clear();
  impl.pattern.resize(0, 0);
  impl.n = 0;
  std::string invalid;
  if (n == 0 || !kernel.IsCompact() || !kernel.IsValid(dims, &invalid)) {
    if (error) {
      *error = "MumpsCholesky: AnalyseKernel needs points and a valid compact kernel" +
               (invalid.empty() ? std::string() : ": " + invalid);
    }
    return false;
  }
  if (!impl.mumps->initialized()) {
    if (error) *error = MumpsError("initialisation", impl.mumps->id());
    return false;
  }
  impl.Announce(kAnalyseKernel, samples);
  impl.mumps->AnalyseKernel(&kernel, points, samples);
  impl.sent_kernel = BaseKernelDescription(kernel);
  if (Infog(impl.mumps->id(), 1) < 0) {
    if (error) *error = MumpsError("analysis", impl.mumps->id());
    return false;
  }
  impl.n = n;
  impl.on_ranks = samples != 0;
  impl.kernel_rows = true;
  ++impl.stats.analyses;
  impl.stats.ordering = UsedOrdering(impl.mumps->id());
  return true;
}

bool MumpsCholesky::FactorizeKernel(const Kernel& kernel, Modulation modulation,
                                    const Eigen::VectorXd& leverage, double added,
                                    std::string* error) {
  Impl& impl = *impl_;
  impl.factorized = false;
  impl.solved_shared = impl.diagonal_shared = false;
  if (!impl.kernel_rows) {
    if (error) *error = "MumpsCholesky: FactorizeKernel called before a successful AnalyseKernel";
    return false;
  }
  if (leverage.size() != impl.n) {
    if (error) *error = "MumpsCholesky: one leverage per sample is needed";
    return false;
  }
  // The ranks recompute k(x_i, x_j) only for a new kernel; the noise and jitter go every time.
  const std::vector<double> description = BaseKernelDescription(kernel);
  bool changed = description != impl.sent_kernel;
  const bool ok = impl.FactorizeWith(
      [&](int percent) {
        impl.Announce(kFactorizeKernel, percent);
        impl.mumps->FactorizeKernel(&kernel, modulation, &leverage, added, changed, percent);
        changed = false;
      },
      error);
  impl.sent_kernel = description;
  return ok;
}

bool MumpsCholesky::ConditionOnNeighbours(const Kernel& kernel, const NeighbourQuery& query,
                                          NeighbourConditionals* result, std::string* error) const {
  Impl& impl = *impl_;
  const Eigen::Index n = impl.n;
  if (!impl.kernel_rows) {
    if (error) *error = "MumpsCholesky: ConditionOnNeighbours needs a successful AnalyseKernel";
    return false;
  }
  if (static_cast<Eigen::Index>(query.block.size()) != n ||
      static_cast<Eigen::Index>(query.target.size()) != n ||
      (!query.weights_are_outputs && query.weights.rows() != n)) {
    if (error)
      *error = "MumpsCholesky: a NeighbourQuery needs one block, target and weight per sample";
    return false;
  }
  if ((query.weights_are_outputs || query.residual) && !impl.outputs_shared) {
    if (error) *error = "MumpsCholesky: a NeighbourQuery of the outputs needs ShareOutputs first";
    return false;
  }
  const std::vector<double> description = BaseKernelDescription(kernel);
  impl.Announce(kConditionals);
  impl.mumps->Conditionals(&query, &kernel, description != impl.sent_kernel, result);
  impl.sent_kernel = description;
  return true;
}

bool MumpsCholesky::NeighbourMedians(const NeighbourMedianQuery& query, Eigen::VectorXd* medians,
                                     std::string* error) const {
  Impl& impl = *impl_;
  const Eigen::Index n = impl.n;
  if (!impl.kernel_rows) {
    if (error) *error = "MumpsCholesky: NeighbourMedians needs a successful AnalyseKernel";
    return false;
  }
  if (query.values.size() != n || static_cast<Eigen::Index>(query.flags.size()) != n ||
      query.k < 0) {
    if (error) *error = "MumpsCholesky: a NeighbourMedianQuery needs one value and flag a sample";
    return false;
  }
  impl.Announce(kNeighbourMedians);
  impl.mumps->NeighbourMedians(&query, medians);
  return true;
}

namespace {
bool Refuse(const char* what, std::string* error) {
  if (error) *error = std::string("MumpsCholesky: ") + what;
  return false;
}
}  // namespace

bool MumpsCholesky::ShareOutputs(const Eigen::MatrixXd& outputs, std::string* error) {
  Impl& impl = *impl_;
  if (!impl.kernel_rows) return Refuse("ShareOutputs needs a successful AnalyseKernel", error);
  if (outputs.rows() != impl.n) return Refuse("ShareOutputs needs one row per sample", error);
  impl.Announce(kShareOutputs);
  impl.mumps->ShareOutputs(&outputs);
  impl.outputs_shared = true;
  impl.solved_shared = false;
  return true;
}

bool MumpsCholesky::ShareOutputsOnRanks(const Eigen::RowVectorXd& offset, std::string* error) {
  Impl& impl = *impl_;
  if (!impl.kernel_rows || !impl.on_ranks)
    return Refuse("ShareOutputsOnRanks needs a successful AnalyseKernelOnRanks", error);
  if (offset.size() != impl.mumps->block_width())
    return Refuse("ShareOutputsOnRanks needs one offset per output", error);
  impl.Announce(kShareOutputs, 1);
  const Eigen::RowVectorXd shift = offset;
  impl.mumps->ShareBlockOutputs(&shift);
  impl.outputs_shared = true;
  impl.solved_shared = false;
  return true;
}

bool MumpsCholesky::SolveSharedOutputs(double* data_fit, std::string* error) {
  Impl& impl = *impl_;
  if (!impl.factorized || !impl.kernel_rows || !impl.outputs_shared)
    return Refuse("SolveSharedOutputs needs ShareOutputs and a successful FactorizeKernel", error);
  impl.Announce(kSolveShared);
  impl.solved_shared = impl.mumps->SolveShared(data_fit);
  if (!impl.solved_shared && error) *error = MumpsError("solve", impl.mumps->id());
  return impl.solved_shared;
}

Eigen::MatrixXd MumpsCholesky::GatherSolution() const {
  const Impl& impl = *impl_;
  if (!impl.solved_shared) return Eigen::MatrixXd();
  impl.Announce(kGatherSolution);
  return impl.mumps->GatherSolution();
}

bool MumpsCholesky::ShareInverseDiagonal(const Eigen::VectorXd& diagonal, std::string* error) {
  Impl& impl = *impl_;
  if (!impl.factorized || !impl.kernel_rows)
    return Refuse("ShareInverseDiagonal needs a successful FactorizeKernel", error);
  if (diagonal.size() != impl.n)
    return Refuse("ShareInverseDiagonal needs one value per sample", error);
  impl.Announce(kShareDiagonal);
  impl.mumps->ShareInverseDiagonal(&diagonal);
  impl.diagonal_shared = true;
  return true;
}

bool MumpsCholesky::ProbeDiagonalOnRows(const std::vector<int>& colour, int colours,
                                        const Eigen::VectorXd& sign, int block,
                                        const std::function<bool()>& should_stop,
                                        std::string* error) {
  Impl& impl = *impl_;
  impl.diagonal_shared = false;
  if (!impl.factorized || !impl.kernel_rows)
    return Refuse("ProbeDiagonalOnRows needs a successful FactorizeKernel", error);
  const bool from_ranks = colour.empty() && sign.size() == 0;
  if (from_ranks && !impl.rows_coloured)
    return Refuse("ProbeDiagonalOnRows: no colours given and none from ColourRows", error);
  if (from_ranks) colours = impl.mumps->rank_colours();
  if ((!from_ranks && (static_cast<int>(colour.size()) != impl.n || sign.size() != impl.n)) ||
      block < 1 || colours < 1)
    return Refuse("ProbeDiagonalOnRows: colours or signs of the wrong size", error);
  impl.Announce(kProbeSetup);
  impl.mumps->ProbeSetup(&colour, &sign, colours, block, true, from_ranks);
  for (int first = 0; first < colours; first += block) {
    if (should_stop && should_stop()) return Refuse("cancelled between probe blocks", error);
    impl.Announce(kProbeBlock, first);
    if (!impl.mumps->ProbeBlock(first, nullptr)) {
      if (Infog(impl.mumps->id(), 1) < 0) {
        if (error) *error = MumpsError("probe solve", impl.mumps->id());
        return false;
      }
      return Refuse("ProbeDiagonalOnRows: a row outside every colour", error);
    }
  }
  impl.diagonal_shared = true;
  return true;
}

bool MumpsCholesky::ScoreBlockMoves(const BlockMoveQuery& query, BlockMoves* result,
                                    std::string* error) const {
  const Impl& impl = *impl_;
  if (!impl.solved_shared || !impl.diagonal_shared) {
    return Refuse("ScoreBlockMoves needs SolveSharedOutputs and the inverse diagonal on the ranks",
                  error);
  }
  impl.Announce(kScoreMoves);
  impl.mumps->ScoreMoves(&query, result);
  return true;
}

bool MumpsCholesky::StochasticGradientOnRows(const StochasticGradientQuery& query,
                                             StochasticGradient* result, std::string* error) const {
  const Impl& impl = *impl_;
  if (!impl.solved_shared)
    return Refuse("StochasticGradientOnRows needs SolveSharedOutputs on the ranks", error);
  if (query.probes < 2) return Refuse("StochasticGradientOnRows needs at least 2 probes", error);
  *result = StochasticGradient();
  impl.Announce(kStochasticGradient);
  if (!impl.mumps->StochasticGradientRows(&query, result)) {
    if (error) *error = MumpsError("probe solve", impl.mumps->id());
    return false;
  }
  return true;
}

bool MumpsCholesky::ColourRows(double distance, std::uint64_t seed, int* colours,
                               std::string* error) {
  Impl& impl = *impl_;
  if (!impl.factorized || !impl.kernel_rows)
    return Refuse("ColourRows needs a successful FactorizeKernel", error);
  if (!(distance > 0.0) || !std::isfinite(distance))
    return Refuse("ColourRows: the distance must be positive and finite", error);
  impl.Announce(kColourRows);
  const int made = impl.mumps->ColourRows(distance, seed);
  impl.rows_coloured = true;
  if (colours) *colours = made;
  return true;
}

std::vector<int> MumpsCholesky::row_colours() const {
  const Impl& impl = *impl_;
  if (!impl.rows_coloured) return {};
  impl.Announce(kGatherColours);
  return impl.mumps->GatherRowColours();
}

long long MumpsCholesky::halo_points() const { return impl_->mumps->halo_points(); }

std::vector<int> MumpsCholesky::row_ranks() const {
  return impl_->kernel_rows ? impl_->mumps->row_ranks() : std::vector<int>();
}

Eigen::MatrixXd MumpsCholesky::Solve(const Eigen::MatrixXd& rhs) const {
  const Impl& impl = *impl_;
  if (!impl.factorized)
    throw std::logic_error("MumpsCholesky::Solve before a successful Factorize");
  if (rhs.rows() != impl.n)
    throw std::invalid_argument("MumpsCholesky::Solve: right-hand side has the wrong size");
  Eigen::MatrixXd solution = rhs;
  if (rhs.cols() == 0 || rhs.rows() == 0) return solution;
  impl.Announce(kSolve);
  impl.mumps->Solve(&solution);
  if (Infog(impl.mumps->id(), 1) < 0)
    throw std::runtime_error(MumpsError("solve", impl.mumps->id()));
  return solution;
}

double MumpsCholesky::LogDeterminant() const { return impl_->log_determinant; }

// The cost of ICNTL(30) grows with the entries asked for: the diagonal alone is far cheaper than
// the whole pattern, yet several times CHOLMOD's (docs/scale_out.md).
SparseMatrix MumpsCholesky::InverseEntries(const SparseMatrix& wanted) const {
  const Impl& impl = *impl_;
  const int n = static_cast<int>(wanted.rows());
  SparseMatrix inverse = wanted;
  if (n == 0) return inverse;
  std::vector<MUMPS_INT> pointers(n + 1), rows(wanted.nonZeros());
  for (int j = 0; j <= n; ++j) pointers[j] = wanted.outerIndexPtr()[j] + 1;
  for (Eigen::Index k = 0; k < wanted.nonZeros(); ++k) rows[k] = wanted.innerIndexPtr()[k] + 1;
  std::vector<double> values(wanted.nonZeros(), 0.0);
  impl.Announce(kInverse);
  impl.mumps->Inverse(&pointers, &rows, &values);
  if (Infog(impl.mumps->id(), 1) < 0)
    throw std::runtime_error(MumpsError("entries of the inverse", impl.mumps->id()));
  // Read back through the (possibly reordered) arrays: column j's entries, located by row.
  double* out = inverse.valuePtr();
  for (int j = 0; j < n; ++j) {
    const int* begin = wanted.innerIndexPtr() + wanted.outerIndexPtr()[j];
    const int* end = wanted.innerIndexPtr() + wanted.outerIndexPtr()[j + 1];
    for (MUMPS_INT k = pointers[j] - 1; k < pointers[j + 1] - 1; ++k) {
      const int row = static_cast<int>(rows[k]) - 1;
      const int* at = std::lower_bound(begin, end, row);
      if (at == end || *at != row)
        throw std::runtime_error("MUMPS returned an inverse entry outside the requested pattern");
      out[at - wanted.innerIndexPtr()] = values[k];
    }
  }
  return inverse;
}

SparseMatrix MumpsCholesky::SparseInverseSubset() const {
  if (!impl_->factorized)
    throw std::logic_error("MumpsCholesky::SparseInverseSubset before a successful Factorize");
  if (!impl_->kernel_rows) return InverseEntries(impl_->pattern);
  // The pattern lives on the ranks: gathered here for this call only.
  impl_->Announce(kGatherPattern);
  return InverseEntries(impl_->mumps->GatherLowerPattern());
}

Eigen::VectorXd MumpsCholesky::InverseDiagonal() const {
  if (!impl_->factorized)
    throw std::logic_error("MumpsCholesky::InverseDiagonal before a successful Factorize");
  const int n = impl_->n;
  SparseMatrix diagonal(n, n);
  diagonal.setIdentity();
  return InverseEntries(diagonal).diagonal();
}

Eigen::VectorXd MumpsCholesky::ProbeDiagonal(const std::vector<int>& colour, int colours,
                                             const Eigen::VectorXd& sign, int block,
                                             const std::function<bool()>& should_stop) const {
  const Impl& impl = *impl_;
  if (!impl.factorized)
    throw std::logic_error("MumpsCholesky::ProbeDiagonal before a successful Factorize");
  const int n = impl.n;
  const bool from_ranks = colour.empty() && sign.size() == 0 && impl.rows_coloured;
  if (from_ranks) colours = impl.mumps->rank_colours();
  if ((!from_ranks && (static_cast<int>(colour.size()) != n || sign.size() != n)) || block < 1)
    throw std::invalid_argument("MumpsCholesky::ProbeDiagonal: colours or signs of the wrong size");
  Eigen::VectorXd diagonal = Eigen::VectorXd::Constant(n, std::nan(""));
  if (n == 0) return diagonal;
  impl.Announce(kProbeSetup);
  impl.mumps->ProbeSetup(&colour, &sign, colours, block, false, from_ranks);
  for (int first = 0; first < colours; first += block) {
    if (should_stop && should_stop()) return Eigen::VectorXd();
    impl.Announce(kProbeBlock, first);
    if (!impl.mumps->ProbeBlock(first, &diagonal))
      throw std::runtime_error(MumpsError("probe solve", impl.mumps->id()));
  }
  for (int i = 0; i < n; ++i) {
    if (std::isnan(diagonal[i]))
      throw std::runtime_error("MumpsCholesky::ProbeDiagonal: a row outside every colour");
  }
  return diagonal;
}

const FactorizationStats& MumpsCholesky::stats() const { return impl_->stats; }

namespace internal {

MPI_Comm GroupComm() {
  EnsureMpi(nullptr, nullptr);
  return TheGroup().comm;
}

void AnnounceRankTask(int code) {
  EnsureMpi(nullptr, nullptr);
  if (TheGroup().rank != 0 || TheGroup().size == 1) return;
  int header[3] = {kRankTask, code, 0};
  BroadcastHeader(header);
}

bool MpiStart(int* argc, char*** argv, int* rank, int* size) {
  const bool here = EnsureMpi(argc, argv);
  *rank = TheGroup().rank;
  *size = TheGroup().size;
  return here;
}

bool MpiServeWorkers() {
  std::map<int, std::unique_ptr<Instance>> instances;
  bool ok = true;
  while (true) {
    int header[3] = {0, 0, 0};
    BroadcastHeader(header);
    const int step = header[0];
    if (step == kStop) break;
    if (step == kCreate) {
      instances[header[1]] = std::make_unique<Instance>(header[2]);
      continue;
    }
    if (step == kRankTask) {
      if (!RunRankTask(header[1])) {
        // Cannot happen while every rank runs the same program; stop rather than desynchronise.
        std::fprintf(stderr, "levgp: error: rank %d: unknown rank task %d\n", TheGroup().rank,
                     header[1]);
        MPI_Abort(MPI_COMM_WORLD, 1);
      }
      continue;
    }
    auto found = instances.find(header[1]);
    if (found == instances.end()) {
      // Cannot happen while rank 0 runs this file's code; stop rather than desynchronise.
      std::fprintf(stderr, "levgp: error: rank %d: unknown MUMPS instance %d\n", TheGroup().rank,
                   header[1]);
      MPI_Abort(MPI_COMM_WORLD, 1);
    }
    Instance& mumps = *found->second;
    switch (step) {
      case kDestroy:
        instances.erase(found);
        break;
      case kAnalyse:
        mumps.Analyse(nullptr);
        break;
      case kFactorize:
        mumps.Factorize(nullptr, header[2]);
        break;
      case kSolve:
        mumps.Solve(nullptr);
        break;
      case kInverse:
        mumps.Inverse(nullptr, nullptr, nullptr);
        break;
      case kAnalyseKernel:
        mumps.AnalyseKernel(nullptr, nullptr, header[2]);
        break;
      case kGatherPattern:
        mumps.GatherLowerPattern();
        break;
      case kFactorizeKernel:
        mumps.FactorizeKernel(nullptr, Modulation::kSmooth, nullptr, 0.0, false, header[2]);
        break;
      case kConditionals:
        mumps.Conditionals(nullptr, nullptr, false, nullptr);
        break;
      case kNeighbourMedians:
        mumps.NeighbourMedians(nullptr, nullptr);
        break;
      case kProbeSetup:
        mumps.ProbeSetup(nullptr, nullptr, 0, 0, false, false);
        break;
      case kProbeBlock:
        mumps.ProbeBlock(header[2], nullptr);
        break;
      case kShareOutputs:
        if (header[2] == 1)
          mumps.ShareBlockOutputs(nullptr);
        else
          mumps.ShareOutputs(nullptr);
        break;
      case kSolveShared:
        mumps.SolveShared(nullptr);
        break;
      case kGatherSolution:
        mumps.GatherSolution();
        break;
      case kShareDiagonal:
        mumps.ShareInverseDiagonal(nullptr);
        break;
      case kScoreMoves:
        mumps.ScoreMoves(nullptr, nullptr);
        break;
      case kStochasticGradient:
        mumps.StochasticGradientRows(nullptr, nullptr);
        break;
      case kColourRows:
        mumps.ColourRows(0.0, 0);
        break;
      case kGatherColours:
        mumps.GatherRowColours();
        break;
      default:
        ok = false;
        break;
    }
  }
  return ok;
}

void MpiStop(bool finalize) {
  Group& group = TheGroup();
  if (group.comm != MPI_COMM_NULL) {
    if (group.rank == 0 && group.size > 1) {
      int header[3] = {kStop, 0, 0};
      BroadcastHeader(header);
    }
    MPI_Comm_free(&group.comm);
    group.comm = MPI_COMM_NULL;
  }
  if (finalize) FinalizeAtExit();
}

}  // namespace internal
}  // namespace levgp
