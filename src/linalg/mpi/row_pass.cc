#include "linalg/mpi/row_pass.h"

#include <cstdio>
#include <cstdlib>
#include <map>

namespace levgp {
namespace internal {
namespace {

std::map<int, RowPassWorker>& Passes() {
  static std::map<int, RowPassWorker> passes;
  return passes;
}

}  // namespace

bool RegisterRowPass(int code, RowPassWorker worker) {
  if (code < 1 || !Passes().emplace(code, worker).second) {
    std::fprintf(stderr, "levgp: internal error: row pass code %d registered twice\n", code);
    std::abort();
  }
  return true;
}

bool RunRowPassWorker(int code, RankRows& rows) {
  const auto found = Passes().find(code);
  if (found == Passes().end()) return false;
  found->second(rows);
  return true;
}

}  // namespace internal
}  // namespace levgp
