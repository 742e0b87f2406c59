// The workers' side of the protocol (protocol.h): ranks > 0 wait for each header rank 0
// broadcasts and run the same step on their copy of the MUMPS instance it names.
#include <mpi.h>

#include <cstdio>
#include <map>
#include <memory>

#include "linalg/mpi/group.h"
#include "linalg/mpi/protocol.h"
#include "linalg/mpi/row_pass.h"
#include "linalg/mpi/session_hooks.h"
#include "linalg/mumps/mumps_instance.h"

namespace levgp {
namespace internal {

bool MpiServeWorkers() {
  std::map<int, std::unique_ptr<MumpsInstance>> instances;
  bool ok = true;
  while (true) {
    int header[3] = {0, 0, 0};
    BroadcastHeader(header);
    const int step = header[0];
    if (step == kStop) break;
    if (step == kCreate) {
      instances[header[1]] = std::make_unique<MumpsInstance>(header[2]);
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
      // Cannot happen while rank 0 runs MumpsCholesky; stop rather than desynchronise.
      std::fprintf(stderr, "levgp: error: rank %d: unknown MUMPS instance %d\n", TheGroup().rank,
                   header[1]);
      MPI_Abort(MPI_COMM_WORLD, 1);
    }
    MumpsInstance& mumps = *found->second;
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
      case kProbeSetup:
        mumps.ProbeSetup(nullptr, nullptr, 0, 0, false, false);
        break;
      case kProbeBlock:
        mumps.ProbeBlock(header[2], nullptr);
        break;
      case kShareOutputs:
        if (header[2] == 1)
          mumps.rank_rows().ShareBlockOutputs(nullptr);
        else
          mumps.rank_rows().ShareOutputs(nullptr);
        break;
      case kSolveShared:
        mumps.SolveShared(nullptr);
        break;
      case kGatherSolution:
        mumps.rank_rows().GatherSolution();
        break;
      case kShareDiagonal:
        mumps.rank_rows().ShareInverseDiagonal(nullptr);
        break;
      case kColourRows:
        mumps.ColourRows(0.0, 0);
        break;
      case kGatherColours:
        mumps.GatherRowColours();
        break;
      case kRowPass:
        if (!RunRowPassWorker(header[2], mumps.rank_rows())) {
          // Cannot happen while every rank runs the same program; stop rather than desynchronise.
          std::fprintf(stderr, "levgp: error: rank %d: unknown row pass %d\n", TheGroup().rank,
                       header[2]);
          MPI_Abort(MPI_COMM_WORLD, 1);
        }
        break;
      default:
        ok = false;
        break;
    }
  }
  return ok;
}

}  // namespace internal
}  // namespace levgp
