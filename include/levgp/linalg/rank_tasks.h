// Work that a layer above linalg runs on every rank of the MpiSession (mpi_session.h), such as each
// rank reading its part of a data file (io/rank_data.h). The model stays "rank 0 drives": rank 0
// calls StartRankTask(code) and then runs the task itself; every other rank, inside ServeWorkers,
// runs the task registered under the same code. Inside a task the ranks talk through the
// collectives below, which every rank must call in the same order. This header shows no MPI type;
// in a build without MUMPS there is one rank and the collectives return at once.
#ifndef LEVGP_LINALG_RANK_TASKS_H_
#define LEVGP_LINALG_RANK_TASKS_H_

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "levgp/export.h"

namespace levgp {

/// Registers `task` under `code` (1 or more, unique) on every process; called from a static
/// initialiser of the file that defines the task, so that every rank of one program has it.
LEVGP_EXPORT void RegisterRankTask(int code, void (*task)());
/// Rank 0: has the workers run the task registered under `code` (rank 0 then runs its own part).
/// Nothing happens on a single process.
LEVGP_EXPORT void StartRankTask(int code);

/// Whether rank tasks reach other processes: true on rank 0 of an MpiSession (mpi_session.h) of
/// more than one rank, whose workers serve in ServeWorkers. Never initialises MPI: a process that
/// was not launched by an MPI launcher, or a program without an MpiSession, answers false and
/// computes alone.
LEVGP_EXPORT bool RankTasksReachOtherRanks();

/// This process's rank in levgp's group, and the group's size (0 and 1 without MPI).
LEVGP_EXPORT int RankIndex();
LEVGP_EXPORT int RankCount();
/// Collective: how many ranks of the group run on this rank's machine (share its memory); 1
/// without MPI.
LEVGP_EXPORT int RanksOnThisMachine();
/// Collectives over levgp's group (all ranks call them, in the same order).
/// Rank 0's *text on every rank.
LEVGP_EXPORT void BroadcastText(std::string* text);
/// Rank 0's *value on every rank.
LEVGP_EXPORT void BroadcastValue(long long* value);
LEVGP_EXPORT void BroadcastDouble(double* value);
/// Rank 0's *values (size and contents) on every rank.
LEVGP_EXPORT void BroadcastDoubles(std::vector<double>* values);
LEVGP_EXPORT void BroadcastInts(std::vector<int>* values);
/// The sum of `value` over the ranks before this one (0 on rank 0).
LEVGP_EXPORT long long SumOverRanksBefore(long long value);
/// The sum over all ranks, on every rank (doubles: in MPI's order, so to rounding).
LEVGP_EXPORT long long SumOverRanks(long long value);
LEVGP_EXPORT double SumOverRanks(double value);
/// Every rank's text, in rank order, on rank 0 (empty elsewhere).
LEVGP_EXPORT std::vector<std::string> GatherTexts(const std::string& text);
/// Every rank's text handed to `consume` on rank 0, in rank order, one at a time (rank 0 never
/// holds two ranks' texts at once); `consume` is not called elsewhere.
LEVGP_EXPORT void SendTextsToRoot(const std::string& text,
                                  const std::function<void(const std::string&)>& consume);
/// A fold in rank order: rank 0 applies `step` to `state`, passes the result to rank 1, which
/// applies its `step`, and so on; rank 0 returns the last rank's result (the others, their own).
/// For what must be computed in file order, such as a hash of the data.
LEVGP_EXPORT std::uint64_t ChainOverRanks(std::uint64_t state,
                                          const std::function<std::uint64_t(std::uint64_t)>& step);
/// Every rank's values concatenated in rank order, on rank 0 (empty elsewhere).
LEVGP_EXPORT std::vector<double> GatherValues(const std::vector<double>& values);

}  // namespace levgp

#endif  // LEVGP_LINALG_RANK_TASKS_H_
