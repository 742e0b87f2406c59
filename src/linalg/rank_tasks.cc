#include "levgp/linalg/rank_tasks.h"

#include <cstdio>
#include <cstdlib>
#include <map>
#include <utility>

#include "levgp/linalg/rank_samples.h"

#ifdef LEVGP_HAVE_MUMPS
#include "linalg/mpi_exchange.h"
#include "linalg/mpi_group.h"
#endif

namespace levgp {
namespace {

std::map<int, void (*)()>& Tasks() {
  static std::map<int, void (*)()> tasks;
  return tasks;
}

struct Store {
  std::map<int, RankBlock> blocks;
  int next_handle = 1;
};

Store& TheStore() {
  static Store store;
  return store;
}

// Drops the blocks of the handle rank 0 broadcasts.
void DropTask() {
  long long handle = 0;
  BroadcastValue(&handle);
  TheStore().blocks.erase(static_cast<int>(handle));
}

constexpr int kDropTask = 1;
[[maybe_unused]] const bool kDropRegistered = (RegisterRankTask(kDropTask, &DropTask), true);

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

void BroadcastValue(long long* value) { MPI_Bcast(value, 1, MPI_LONG_LONG, 0, internal::GroupComm()); }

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
#else
void StartRankTask(int) {}
int RankIndex() { return 0; }
int RankCount() { return 1; }
void BroadcastText(std::string*) {}
void BroadcastValue(long long*) {}
long long SumOverRanksBefore(long long) { return 0; }
long long SumOverRanks(long long value) { return value; }
std::vector<std::string> GatherTexts(const std::string& text) { return {text}; }
std::vector<double> GatherValues(const std::vector<double>& values) { return values; }
#endif

int StoreRankBlock(RankBlock block) {
  Store& store = TheStore();
  const int handle = store.next_handle++;  // every rank counts alike
  store.blocks[handle] = std::move(block);
  return handle;
}

const RankBlock* FindRankBlock(int handle) {
  const auto found = TheStore().blocks.find(handle);
  return found == TheStore().blocks.end() ? nullptr : &found->second;
}

void DropRankSamples(int handle) {
  StartRankTask(kDropTask);
  long long value = handle;
  BroadcastValue(&value);
  TheStore().blocks.erase(handle);
}

}  // namespace levgp
