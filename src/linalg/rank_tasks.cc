#include "levgp/linalg/rank_tasks.h"

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <utility>

#ifdef LEVGP_HAVE_MUMPS
#include "linalg/mpi/exchange.h"
#include "linalg/mpi/group.h"
#endif

namespace levgp {
namespace {

std::map<int, void (*)()>& Tasks() {
  static std::map<int, void (*)()> tasks;
  return tasks;
}

}  // namespace

void RegisterRankTask(int code, void (*task)()) {
  if (code < 1 || !Tasks().emplace(code, task).second) {
    std::fprintf(stderr, "levgp: internal error: rank task code %d registered twice\n", code);
    std::abort();
  }
}

#ifdef LEVGP_HAVE_MUMPS
namespace internal {
bool RunRankTask(int code) {
  const auto found = Tasks().find(code);
  if (found == Tasks().end()) return false;
  found->second();
  return true;
}
}  // namespace internal

void StartRankTask(int code) { internal::AnnounceRankTask(code); }

int RankIndex() {
  int rank = 0;
  MPI_Comm_rank(internal::GroupComm(), &rank);
  return rank;
}

int RankCount() {
  int size = 1;
  MPI_Comm_size(internal::GroupComm(), &size);
  return size;
}

void BroadcastText(std::string* text) {
  const MPI_Comm comm = internal::GroupComm();
  long long size = static_cast<long long>(text->size());
  MPI_Bcast(&size, 1, MPI_LONG_LONG, 0, comm);
  text->resize(static_cast<size_t>(size));
  if (size > 0) MPI_Bcast(&(*text)[0], static_cast<int>(size), MPI_CHAR, 0, comm);
}

void BroadcastValue(long long* value) {
  MPI_Bcast(value, 1, MPI_LONG_LONG, 0, internal::GroupComm());
}

void BroadcastDouble(double* value) { MPI_Bcast(value, 1, MPI_DOUBLE, 0, internal::GroupComm()); }

int RanksOnThisMachine() {
  MPI_Comm machine = MPI_COMM_NULL;
  MPI_Comm_split_type(internal::GroupComm(), MPI_COMM_TYPE_SHARED, RankIndex(), MPI_INFO_NULL,
                      &machine);
  int size = 1;
  MPI_Comm_size(machine, &size);
  MPI_Comm_free(&machine);
  return size;
}

void BroadcastDoubles(std::vector<double>* values) {
  long long size = static_cast<long long>(values->size());
  BroadcastValue(&size);
  values->resize(static_cast<size_t>(size));
  if (size > 0)
    MPI_Bcast(values->data(), static_cast<int>(size), MPI_DOUBLE, 0, internal::GroupComm());
}

void BroadcastInts(std::vector<int>* values) {
  long long size = static_cast<long long>(values->size());
  BroadcastValue(&size);
  values->resize(static_cast<size_t>(size));
  if (size > 0)
    MPI_Bcast(values->data(), static_cast<int>(size), MPI_INT, 0, internal::GroupComm());
}

long long SumOverRanksBefore(long long value) {
  long long before = 0;
  MPI_Exscan(&value, &before, 1, MPI_LONG_LONG, MPI_SUM, internal::GroupComm());
  return RankIndex() == 0 ? 0 : before;  // MPI leaves rank 0's result undefined
}

long long SumOverRanks(long long value) {
  long long sum = 0;
  MPI_Allreduce(&value, &sum, 1, MPI_LONG_LONG, MPI_SUM, internal::GroupComm());
  return sum;
}

double SumOverRanks(double value) {
  double sum = 0.0;
  MPI_Allreduce(&value, &sum, 1, MPI_DOUBLE, MPI_SUM, internal::GroupComm());
  return sum;
}

namespace {
// Every rank's items on rank 0, concatenated in rank order.
template <typename T>
std::vector<T> GatherItems(const T* items, int count) {
  const MPI_Comm comm = internal::GroupComm();
  const int size = RankCount();
  std::vector<int> counts(size, 0);
  MPI_Gather(&count, 1, MPI_INT, counts.data(), 1, MPI_INT, 0, comm);
  const std::vector<int> offsets = internal::Displacements(counts);
  std::vector<T> all(RankIndex() == 0 ? static_cast<size_t>(offsets.back()) + counts.back() : 0);
  MPI_Gatherv(items, count, internal::TypeOf(items), all.data(), counts.data(), offsets.data(),
              internal::TypeOf(items), 0, comm);
  return all;
}
}  // namespace

std::vector<std::string> GatherTexts(const std::string& text) {
  const std::vector<char> all = GatherItems(text.data(), static_cast<int>(text.size()));
  const std::vector<double> sizes = GatherValues({static_cast<double>(text.size())});
  std::vector<std::string> texts;
  size_t at = 0;
  for (double size : sizes) {
    texts.emplace_back(all.begin() + at, all.begin() + at + static_cast<size_t>(size));
    at += static_cast<size_t>(size);
  }
  return texts;
}

std::vector<double> GatherValues(const std::vector<double>& values) {
  return GatherItems(values.data(), static_cast<int>(values.size()));
}

std::uint64_t ChainOverRanks(std::uint64_t state,
                             const std::function<std::uint64_t(std::uint64_t)>& step) {
  const MPI_Comm comm = internal::GroupComm();
  constexpr int kTag = 62;
  const int rank = RankIndex(), ranks = RankCount();
  if (rank > 0) MPI_Recv(&state, 1, MPI_UINT64_T, rank - 1, kTag, comm, MPI_STATUS_IGNORE);
  state = step(state);
  if (ranks == 1) return state;
  MPI_Send(&state, 1, MPI_UINT64_T, (rank + 1) % ranks, kTag, comm);
  if (rank == 0) MPI_Recv(&state, 1, MPI_UINT64_T, ranks - 1, kTag, comm, MPI_STATUS_IGNORE);
  return state;
}

void SendTextsToRoot(const std::string& text,
                     const std::function<void(const std::string&)>& consume) {
  const MPI_Comm comm = internal::GroupComm();
  constexpr int kTag = 61;
  if (RankIndex() != 0) {
    long long size = static_cast<long long>(text.size());
    MPI_Send(&size, 1, MPI_LONG_LONG, 0, kTag, comm);
    // In pieces below MPI's int count.
    constexpr long long kPiece = 1LL << 30;
    for (long long at = 0; at < size; at += kPiece) {
      MPI_Send(text.data() + at, static_cast<int>(std::min(kPiece, size - at)), MPI_CHAR, 0, kTag,
               comm);
    }
    return;
  }
  consume(text);
  std::string received;
  for (int r = 1; r < RankCount(); ++r) {
    long long size = 0;
    MPI_Recv(&size, 1, MPI_LONG_LONG, r, kTag, comm, MPI_STATUS_IGNORE);
    received.assign(static_cast<size_t>(size), '\0');
    constexpr long long kPiece = 1LL << 30;
    for (long long at = 0; at < size; at += kPiece) {
      MPI_Recv(&received[static_cast<size_t>(at)], static_cast<int>(std::min(kPiece, size - at)),
               MPI_CHAR, r, kTag, comm, MPI_STATUS_IGNORE);
    }
    consume(received);
  }
}
#else
void StartRankTask(int) {}
int RankIndex() { return 0; }
int RankCount() { return 1; }
void BroadcastText(std::string*) {}
void BroadcastValue(long long*) {}
void BroadcastDouble(double*) {}
int RanksOnThisMachine() { return 1; }
void BroadcastDoubles(std::vector<double>*) {}
void BroadcastInts(std::vector<int>*) {}
long long SumOverRanksBefore(long long) { return 0; }
long long SumOverRanks(long long value) { return value; }
double SumOverRanks(double value) { return value; }
std::vector<std::string> GatherTexts(const std::string& text) { return {text}; }
std::vector<double> GatherValues(const std::vector<double>& values) { return values; }
void SendTextsToRoot(const std::string& text,
                     const std::function<void(const std::string&)>& consume) {
  consume(text);
}
std::uint64_t ChainOverRanks(std::uint64_t state,
                             const std::function<std::uint64_t(std::uint64_t)>& step) {
  return step(state);
}
#endif

}  // namespace levgp
