// The stochastic gradient on the ranks (rank_passes.h): MarginalLikelihood::StochasticGradients'
// loop over each rank's own rows.
#ifdef LEVGP_HAVE_MUMPS
#include <algorithm>
#include <cmath>
#include <vector>

#include "likelihood/rank_passes/pass_context.h"
#include "likelihood/rank_passes/rank_passes.h"
#include "linalg/probe_signs.h"

namespace levgp {
namespace internal {
namespace {

// Hutchinson's estimate from the per-probe samples of one trace (samples[p * stride], p <
// probes): data - m/2 mean, and its standard error m/2 sd / sqrt(probes), as
// MarginalLikelihood::StochasticGradients finishes its own.
void FinishTrace(double data, const double* samples, int probes, int stride, double m,
                 double* value, double* standard_error) {
  double mean = 0.0;
  for (int p = 0; p < probes; ++p) mean += samples[p * stride];
  mean /= probes;
  double spread = 0.0;
  for (int p = 0; p < probes; ++p)
    spread += (samples[p * stride] - mean) * (samples[p * stride] - mean);
  *value = data - 0.5 * m * mean;
  *standard_error = 0.5 * m * std::sqrt(spread / ((probes - 1.0) * probes));
}

bool StochasticGradientRows(RankRows& rows, const StochasticGradientQuery* query,
                            StochasticGradient* result) {
  Group& group = TheGroup();
  unsigned long long numbers[5] = {0, 0, 0, 0, 0};  // probes, seed, evaluation, leverage, hyper
  if (group.rank == 0) {
    numbers[0] = static_cast<unsigned long long>(query->probes);
    numbers[1] = query->seed;
    numbers[2] = static_cast<unsigned long long>(query->evaluation);
    numbers[3] = query->leverage ? 1 : 0;
    numbers[4] = query->hyper ? 1 : 0;
  }
  MPI_Bcast(numbers, 5, MPI_UNSIGNED_LONG_LONG, 0, group.comm);
  const int probes = static_cast<int>(numbers[0]);
  const bool want_leverage = numbers[3] != 0, want_hyper = numbers[4] != 0;
  const size_t local = rows.ids().size();
  std::vector<double> z(local * probes);
  for (size_t a = 0; a < local; ++a)
    for (int p = 0; p < probes; ++p)
      z[a * probes + p] = ProbeSign(numbers[1], static_cast<int>(numbers[2]), p, rows.ids()[a]);
  std::vector<double> u;
  if (!rows.SolveOnRows(z, probes, &u)) return false;
  const ModulationTable table(rows.modulation(), rows.leverage());
  const int m = rows.outputs_width();
  const int num_hyper = rows.kernel().NumHyperparameters();
  const double noise = rows.kernel().noise_variance();
  constexpr int kParts = 64;
  std::vector<double> row_gradients(2 * static_cast<size_t>(rows.own()),
                                    0.0);  // gradient, stderr per row
  // Per part: the data terms (num_hyper), then the trace terms (probes x num_hyper).
  const size_t stride = static_cast<size_t>(num_hyper) * (1 + probes);
  std::vector<double> hyper_parts(want_hyper ? kParts * stride : 0, 0.0);
  const int threads = ThreadCount(
      0, (want_hyper ? 50.0 : 10.0) * static_cast<double>(rows.columns().size()) * probes);
#pragma omp parallel for schedule(dynamic, 1) num_threads(threads) if (threads > 1)
  for (int part = 0; part < kParts; ++part) {
    std::vector<double> trace(probes), q(probes), base_gradient(std::max(num_hyper - 1, 1));
    double* hyper = want_hyper ? &hyper_parts[part * stride] : nullptr;
    const int begin = static_cast<int>(static_cast<long long>(rows.own()) * part / kParts);
    const int end = static_cast<int>(static_cast<long long>(rows.own()) * (part + 1) / kParts);
    for (int a = begin; a < end; ++a) {
      double data = 0.0;
      std::fill(trace.begin(), trace.end(), 0.0);
      const double* ua = &u[static_cast<size_t>(a) * probes];
      const double* za = &z[static_cast<size_t>(a) * probes];
      for (int e = rows.pointers()[a]; e < rows.pointers()[a + 1]; ++e) {
        const int j = rows.columns()[e];
        const double b = rows.base()[e];
        double w = 0.0;
        for (int o = 0; o < m; ++o)
          w += rows.alpha()[static_cast<size_t>(a) * m + o] *
               rows.alpha()[static_cast<size_t>(j) * m + o];
        w *= 0.5;
        const double* uj = &u[static_cast<size_t>(j) * probes];
        const double* zj = &z[static_cast<size_t>(j) * probes];
        for (int p = 0; p < probes; ++p) q[p] = 0.5 * (ua[p] * zj[p] + uj[p] * za[p]);
        if (want_leverage && j != a) {
          const double slope = 2.0 * table.Derivative(a, j) * b;
          data += w * slope;
          for (int p = 0; p < probes; ++p) trace[p] += slope * q[p];
        }
        if (want_hyper && rows.ids()[j] <= rows.ids()[a]) {
          const double multiplicity = j == a ? 1.0 : 2.0;
          rows.kernel().GradientGivenValue(rows.Point(a), rows.Point(j), rows.dims(), b,
                                           base_gradient.data());
          const double mod = table.Value(a, j);
          for (int h = 0; h + 1 < num_hyper; ++h) {
            const double dk = multiplicity * mod * base_gradient[h];
            hyper[h] += w * dk;
            for (int p = 0; p < probes; ++p) hyper[num_hyper * (1 + p) + h] += dk * q[p];
          }
          if (j == a) {
            hyper[num_hyper - 1] += w * noise;
            for (int p = 0; p < probes; ++p)
              hyper[num_hyper * (1 + p) + num_hyper - 1] += noise * q[p];
          }
        }
      }
      if (want_leverage) {
        FinishTrace(data, trace.data(), probes, 1, m, &row_gradients[2 * static_cast<size_t>(a)],
                    &row_gradients[2 * static_cast<size_t>(a) + 1]);
      }
    }
  }
  if (want_leverage) {
    if (group.rank == 0) {
      result->leverage.resize(rows.n());
      result->leverage_stderr.resize(rows.n());
    }
    rows.GatherOwnRows(row_gradients.data(), 2, [&](int id, const double* row) {
      result->leverage[id] = row[0];
      result->leverage_stderr[id] = row[1];
    });
  }
  if (want_hyper) {
    std::vector<double> sum(stride, 0.0), total(stride, 0.0);
    for (int part = 0; part < kParts; ++part)
      for (size_t t = 0; t < stride; ++t) sum[t] += hyper_parts[part * stride + t];
    MPI_Reduce(sum.data(), total.data(), static_cast<int>(stride), MPI_DOUBLE, MPI_SUM, 0,
               group.comm);
    if (group.rank == 0) {
      result->log_hyper.resize(num_hyper);
      result->log_hyper_stderr.resize(num_hyper);
      for (int h = 0; h < num_hyper; ++h) {
        FinishTrace(total[h], &total[num_hyper + h], probes, num_hyper, m, &result->log_hyper[h],
                    &result->log_hyper_stderr[h]);
      }
    }
  }
  return true;
}

const bool kRegistered = RegisterRowPass(kStochasticGradientPass, [](RankRows& rows) {
  StochasticGradientRows(rows, nullptr, nullptr);
});

}  // namespace

bool StochasticGradientOnRanks(const DistributedFactorization& ranks,
                               const StochasticGradientQuery& query, StochasticGradient* result,
                               std::string* error) {
  if (query.probes < 2) {
    if (error) *error = "StochasticGradientOnRows: at least 2 probes are needed";
    return false;
  }
  *result = StochasticGradient();
  return ranks.RunRowPass(
      kStochasticGradientPass, "StochasticGradientOnRows", DistributedFactorization::kRowSolution,
      nullptr, [&](RankRows& rows, bool) { return StochasticGradientRows(rows, &query, result); },
      error);
}

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_HAVE_MUMPS
