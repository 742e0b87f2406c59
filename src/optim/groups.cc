#include "levgp/optim/groups.h"

namespace levgp {

bool CheckGroups(const std::vector<int>& groups, int n, std::string* error) {
  std::string problem;
  if (!groups.empty() && groups.size() != static_cast<size_t>(n)) {
    problem = "groups need one id per sample (" + std::to_string(groups.size()) + " ids for " +
              std::to_string(n) + " samples)";
  }
  for (size_t i = 0; i < groups.size() && problem.empty(); ++i) {
    if (groups[i] < 0) {
      problem = "invalid groups: groups[" + std::to_string(i) + "] is " +
                std::to_string(groups[i]) + "; group ids must be >= 0";
    }
  }
  if (!problem.empty() && error) *error = problem;
  return problem.empty();
}

}  // namespace levgp
