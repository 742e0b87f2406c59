// Tied leverages: the `groups` argument of LeveragedGP::Fit, RobustFit::Fit, RobustStart::Fit and
// BinaryLeverageSearch::Search, one id per sample, the samples sharing an id sharing one leverage
// (the samples of one demonstration, good or bad as a whole).
#ifndef LEVGP_OPTIM_GROUPS_H_
#define LEVGP_OPTIM_GROUPS_H_

#include <string>
#include <vector>

#include "levgp/export.h"

namespace levgp {

/// Whether `groups` ties the leverages of n samples: empty, or one id >= 0 per sample. False with
/// *error (when not null) naming the problem: the counts, or the first negative id.
LEVGP_EXPORT bool CheckGroups(const std::vector<int>& groups, int n, std::string* error);

}  // namespace levgp

#endif  // LEVGP_OPTIM_GROUPS_H_
