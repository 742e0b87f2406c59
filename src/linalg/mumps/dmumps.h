// MUMPS's C interface as levgp reads it: its 1-based control and information arrays, the jobs, and
// its errors in words. The files of src/linalg/mumps/ (and those that hold a MumpsInstance) are
// the only ones that include dmumps_c.h.
#ifndef LEVGP_SRC_LINALG_MUMPS_DMUMPS_H_
#define LEVGP_SRC_LINALG_MUMPS_DMUMPS_H_

#include <dmumps_c.h>

#include <string>

namespace levgp {
namespace internal {

// MUMPS's arrays are documented 1-based (ICNTL(7) is icntl[6]).
inline MUMPS_INT& Icntl(DMUMPS_STRUC_C& id, int i) { return id.icntl[i - 1]; }
inline MUMPS_INT Infog(const DMUMPS_STRUC_C& id, int i) { return id.infog[i - 1]; }
inline double Rinfog(const DMUMPS_STRUC_C& id, int i) { return id.rinfog[i - 1]; }

constexpr MUMPS_INT kJobInit = -1;
constexpr MUMPS_INT kJobEnd = -2;
constexpr MUMPS_INT kJobAnalyse = 1;
constexpr MUMPS_INT kJobFactorize = 2;
constexpr MUMPS_INT kJobSolve = 3;

/// The ordering code of a MumpsInstance: ICNTL(7), or kParallelCode for the parallel analysis.
constexpr int kParallelCode = -1;

/// "MUMPS <phase> failed: INFOG(1) = ..., INFOG(2) = ... (what INFOG(1) means)".
std::string MumpsError(const char* phase, const DMUMPS_STRUC_C& id);
/// What the last analysis used: INFOG(32) = 2 after a parallel one, whose tool INFOG(7) names
/// (1 PT-Scotch, 2 ParMETIS); otherwise the sequential ordering of INFOG(7).
std::string UsedOrdering(const DMUMPS_STRUC_C& id);

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_SRC_LINALG_MUMPS_DMUMPS_H_
