#include "linalg/mumps/mumps_instance.h"

#include <mpi.h>

#include <algorithm>
#include <sstream>

#include "linalg/mpi/group.h"

namespace levgp {
namespace internal {
namespace {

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

}  // namespace

std::string MumpsError(const char* phase, const DMUMPS_STRUC_C& id) {
  std::ostringstream s;
  s << "MUMPS " << phase << " failed: INFOG(1) = " << Infog(id, 1)
    << ", INFOG(2) = " << Infog(id, 2) << " (" << Meaning(Infog(id, 1)) << ")";
  return s.str();
}

std::string UsedOrdering(const DMUMPS_STRUC_C& id) {
  if (Infog(id, 32) == 2) return Infog(id, 7) == 2 ? "parmetis" : "pt-scotch";
  return OrderingName(Infog(id, 7));
}

MumpsInstance::MumpsInstance(int icntl7) {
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
  Icntl(id_, 18) = 3;  // distributed assembled input: pattern at analysis, values at factorisation
  Icntl(id_, 20) = 0;  // dense right-hand sides ...
  Icntl(id_, 21) = 0;  // ... and solutions, on rank 0
  // Sequential analysis: MUMPS gathers the graph on rank 0 and orders it there. Parallel: every
  // rank orders its part of the graph with PT-Scotch (ICNTL(29) = 1), so no rank holds it all.
  Icntl(id_, 28) = icntl7 == kParallelCode ? 2 : 1;
  Icntl(id_, 29) = 1;
  Icntl(id_, 33) = 1;  // the determinant, for log det K
  initialized_ = Infog(id_, 1) >= 0;
  rank_rows_.set_solver(
      [this](const std::vector<double>& own_rhs, int width, std::vector<double>* solution) {
        return SolveOnRows(own_rhs, width, solution);
      });
}

MumpsInstance::~MumpsInstance() {
  id_.job = kJobEnd;
  dmumps_c(&id_);
}

void MumpsInstance::Analyse(const SparseMatrix* lower) {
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

void MumpsInstance::Factorize(const SparseMatrix* lower, int icntl14) {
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

void MumpsInstance::Solve(Eigen::MatrixXd* rhs) {
  if (TheGroup().rank == 0) {
    id_.rhs = rhs->data();
    id_.nrhs = static_cast<MUMPS_INT>(rhs->cols());
    id_.lrhs = static_cast<MUMPS_INT>(rhs->rows());
  }
  id_.job = kJobSolve;
  dmumps_c(&id_);
  id_.rhs = nullptr;
}

void MumpsInstance::AnalyseKernel(const Kernel* kernel, const Eigen::MatrixXd* points,
                                  int samples) {
  rank_rows_.Distribute(kernel, points, samples);
  if (TheGroup().rank == 0) id_.n = rank_rows_.n();
  const std::vector<int>& ids = rank_rows_.ids();
  const std::vector<int>& columns = rank_rows_.columns();
  rows_.clear();
  cols_.clear();
  rank_rows_.ForEachLowerEntry([&](int a, int e) {
    rows_.push_back(ids[a] + 1);
    cols_.push_back(ids[columns[e]] + 1);
  });
  values_.assign(rows_.size(), 0.0);
  order_.clear();  // the values of Factorize's path would go to other ranks now
  counts_.clear();
  offsets_.clear();
  AnalyseEntries();
}

void MumpsInstance::FactorizeKernel(const Kernel* kernel, Modulation modulation,
                                    const Eigen::VectorXd* leverage, double added,
                                    bool kernel_changed, int icntl14) {
  rank_rows_.AssembleLower(kernel, modulation, leverage, added, kernel_changed, &values_);
  id_.a_loc = values_.data();
  Icntl(id_, 14) = icntl14;
  id_.job = kJobFactorize;
  dmumps_c(&id_);
}

bool MumpsInstance::SolveOnRows(const std::vector<double>& own_rhs, int width,
                                std::vector<double>* solution) {
  const int leading = std::max(rank_rows_.own(), 1);
  std::vector<MUMPS_INT> rhs_rows(leading);
  std::vector<double> rhs(static_cast<size_t>(leading) * std::max(width, 1), 0.0);
  for (int a = 0; a < rank_rows_.own(); ++a) {
    rhs_rows[a] = rank_rows_.ids()[a] + 1;
    for (int o = 0; o < width; ++o)
      rhs[static_cast<size_t>(o) * leading + a] = own_rhs[static_cast<size_t>(a) * width + o];
  }
  std::vector<MUMPS_INT> rows;
  std::vector<double> distributed;
  if (!SolveDistributed(&rhs_rows, &rhs, rank_rows_.own(), width, &rows, &distributed))
    return false;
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
  solution->assign(rank_rows_.ids().size() * width, 0.0);
  rank_rows_.RouteToOwners(samples, values, width, solution);  // the own rows come first
  rank_rows_.ShareHalo(solution, width);
  return true;
}

bool MumpsInstance::SolveShared(double* data_fit) {
  Group& group = TheGroup();
  const std::vector<double>& outputs = rank_rows_.outputs();
  const std::vector<double>& alpha = rank_rows_.alpha();
  if (!SolveOnRows(outputs, rank_rows_.outputs_width(), rank_rows_.mutable_alpha())) return false;
  double local = 0.0, total = 0.0;
  for (size_t t = 0; t < static_cast<size_t>(rank_rows_.own()) * rank_rows_.outputs_width(); ++t)
    local += outputs[t] * alpha[t];
  MPI_Reduce(&local, &total, 1, MPI_DOUBLE, MPI_SUM, 0, group.comm);
  if (data_fit) *data_fit = total;
  return true;
}

SparseMatrix MumpsInstance::GatherLowerPattern() {
  Group& group = TheGroup();
  const RootGather gather(group.comm, static_cast<int>(rows_.size()));
  const std::vector<MUMPS_INT> rows = gather.Gather(rows_.data(), 1);
  const std::vector<MUMPS_INT> cols = gather.Gather(cols_.data(), 1);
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

void MumpsInstance::AnalyseEntries() {
  id_.nnz_loc = static_cast<MUMPS_INT8>(rows_.size());
  id_.irn_loc = rows_.data();
  id_.jcn_loc = cols_.data();
  id_.a_loc = values_.data();
  id_.job = kJobAnalyse;
  dmumps_c(&id_);
}

bool MumpsInstance::SolveDistributed(std::vector<MUMPS_INT>* rhs_rows, std::vector<double>* rhs,
                                     int local, int nrhs, std::vector<MUMPS_INT>* rows,
                                     std::vector<double>* solution) {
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

void MumpsInstance::Inverse(std::vector<MUMPS_INT>* pointers, std::vector<MUMPS_INT>* rows,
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

}  // namespace internal
}  // namespace levgp
