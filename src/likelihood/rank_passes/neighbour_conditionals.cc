// NeighbourQuery on the ranks (rank_passes.h): the local predictive of the flip search and the
// robust start, each rank its own rows.
#ifdef LEVGP_HAVE_MUMPS
#include <algorithm>
#include <vector>

#include "kernels/neighbour_conditional.h"
#include "likelihood/rank_passes/pass_context.h"
#include "likelihood/rank_passes/rank_passes.h"

namespace levgp {
namespace internal {
namespace {

void Conditionals(RankRows& rows, const NeighbourQuery* query, const Kernel* kernel,
                  bool kernel_changed, NeighbourConditionals* result) {
  Group& group = TheGroup();
  // m, explained, leave_out, max_given, weights_are_outputs, residual
  int header[6] = {0, 0, 0, 0, 0, 0};
  if (group.rank == 0) {
    header[0] =
        query->weights_are_outputs ? rows.outputs_width() : static_cast<int>(query->weights.cols());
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
  const double noise = rows.ShareKernel(kernel, kernel_changed);
  const int sent = from_outputs ? 0 : m;
  const int width = sent + 2;  // in: block, target, weights (unless they are Y)
  const std::vector<double> in = rows.ScatterPointValues(
      [&](int id, double* out) {
        out[0] = query->block[id];
        out[1] = query->target[id];
        for (int o = 0; o < sent; ++o) out[2 + o] = query->weights(id, o);
      },
      width);
  // Y of the own rows is here since ShareOutputs; the halo's comes from its owners.
  std::vector<double> outputs;
  if (from_outputs) {
    outputs.assign(rows.ids().size() * static_cast<size_t>(m), 0.0);
    std::copy(rows.outputs().begin(), rows.outputs().end(), outputs.begin());
    rows.ShareHalo(&outputs, m);
  }
  const int out_width = m + 2;  // out: mean (or residual), explained, prior
  std::vector<double> out(static_cast<size_t>(rows.own()) * out_width, 0.0);
  const int threads = ThreadCount(0, 2e4 * rows.own());
#pragma omp parallel num_threads(threads) if (threads > 1)
  {
    NeighbourScratch scratch;
#pragma omp for schedule(dynamic, 64)
    for (int a = 0; a < rows.own(); ++a) {
      const double goal = in[static_cast<size_t>(a) * width + 1];
      if (goal < 0.0) continue;
      double* row = &out[static_cast<size_t>(a) * out_width];
      ConditionRow(
          rows.kernel(), rows.dims(), noise, header[2], header[3], a,
          &rows.columns()[rows.pointers()[a]], &rows.base()[rows.pointers()[a]],
          rows.pointers()[a + 1] - rows.pointers()[a],
          [&](int j) { return in[static_cast<size_t>(j) * width] == goal; },
          [&rows](int j) { return rows.ids()[j]; },
          [&](int j, int o) {
            return from_outputs ? outputs[static_cast<size_t>(j) * m + o]
                                : in[static_cast<size_t>(j) * width + 2 + o];
          },
          m, [&rows](int j) { return rows.Point(j); }, row, row + m + 1,
          want_explained ? row + m : nullptr, &scratch);
      if (residual)
        for (int o = 0; o < m; ++o)
          row[o] = rows.outputs()[static_cast<size_t>(a) * m + o] - row[o];
    }
  }
  if (group.rank == 0) {
    const int n = rows.n();
    result->mean = Eigen::MatrixXd::Zero(n, m);
    result->prior = Eigen::VectorXd::Zero(n);
    result->explained = Eigen::VectorXd::Zero(want_explained ? n : 0);
  }
  rows.GatherOwnRows(out.data(), out_width, [&](int id, const double* row) {
    for (int o = 0; o < m; ++o) result->mean(id, o) = row[o];
    if (want_explained) result->explained[id] = row[m];
    result->prior[id] = row[m + 1];
  });
}

const bool kRegistered = RegisterRowPass(kConditionalsPass, [](RankRows& rows) {
  Conditionals(rows, nullptr, nullptr, false, nullptr);
});

}  // namespace

bool ConditionOnRanks(const DistributedFactorization& ranks, const Kernel& kernel,
                      const NeighbourQuery& query, NeighbourConditionals* result,
                      std::string* error) {
  const Eigen::Index n = ranks.num_rows();
  if (static_cast<Eigen::Index>(query.block.size()) != n ||
      static_cast<Eigen::Index>(query.target.size()) != n ||
      (!query.weights_are_outputs && query.weights.rows() != n)) {
    if (error) *error = "ConditionOnNeighbours: one block, target and weight per sample is needed";
    return false;
  }
  const bool outputs = query.weights_are_outputs || query.residual;
  return ranks.RunRowPass(
      kConditionalsPass, "ConditionOnNeighbours",
      outputs ? DistributedFactorization::kRowOutputs : 0u, &kernel,
      [&](RankRows& rows, bool kernel_changed) {
        Conditionals(rows, &query, &kernel, kernel_changed, result);
        return true;
      },
      error);
}

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_HAVE_MUMPS
