#include "optim/subsample.h"

#include <algorithm>
#include <functional>
#include <memory>
#include <numeric>
#include <random>
#include <string>

#include "levgp/kernels/neighbour_search.h"
#include "levgp/likelihood/vecchia_likelihood.h"

namespace levgp {
namespace internal {

std::vector<int> SeededSubsample(int n, int size, std::uint64_t seed) {
  std::vector<int> order(n);
  std::iota(order.begin(), order.end(), 0);
  std::mt19937_64 rng(seed);
  std::shuffle(order.begin(), order.end(), rng);
  order.resize(std::min(n, size));
  std::sort(order.begin(), order.end());
  return order;
}

namespace {

// SubsampleFor's choice: 0 for a seeded random subsample, else the number of windows.
int WindowsFor(long long n, const Kernel& kernel, int size, double max_mean_neighbours) {
  const double kept = max_mean_neighbours * static_cast<double>(size) / std::max(n, 1LL);
  if (!kernel.IsCompact() || max_mean_neighbours <= 0.0 || kept >= kMinSubsampleNeighbours)
    return 0;
  // Up to four windows (one region alone would speak for a field that need not be stationary),
  // each of at least four supports' worth of samples, so that most of its points keep most of
  // their neighbours (a window of 50 with 40 per support was nearly all edge, and found half the
  // outliers a random subsample found).
  return std::max(1, std::min(4, static_cast<int>(size / (4.0 * max_mean_neighbours))));
}

}  // namespace

std::vector<int> DensityPreservingSubsample(const MarginalLikelihood& likelihood,
                                            const Kernel& kernel, int size, int windows,
                                            std::uint64_t seed) {
  const int n = likelihood.num_samples();
  if (size >= n) return SeededSubsample(n, n, seed);
  windows = std::max(1, std::min(windows, size));
  // The k nearest other samples of a centre, nearest first (ties to the lower sample).
  std::function<std::vector<int>(int, int)> nearest_of;
  std::unique_ptr<RadiusSearch> search;
  if (likelihood.samples_on_ranks()) {
    nearest_of = [&](int centre, int k) {
      Eigen::MatrixXd point, unused;
      GatherRankRows(likelihood.rank_samples(), {centre}, &point, &unused);
      const std::vector<long long> nearest =
          NearestSamples(likelihood.rank_samples(), point.row(0), kernel.input_scales(), k, centre);
      return std::vector<int>(nearest.begin(), nearest.end());
    };
  } else {
    search =
        std::make_unique<RadiusSearch>(ScaledInputs(likelihood.kernel_matrix().inputs(), kernel));
    nearest_of = [&search](int centre, int k) {
      const Eigen::MatrixXi nearest = search->Nearest(centre, 1, k, 1);
      return std::vector<int>(nearest.data(), nearest.data() + nearest.size());
    };
  }
  // Centres in a seeded order; a window that overlaps earlier ones adds fewer rows, and the next
  // centre tops the subsample up.
  std::vector<int> order(n);
  std::iota(order.begin(), order.end(), 0);
  std::mt19937_64 rng(seed);
  std::shuffle(order.begin(), order.end(), rng);
  const int per_window = (size + windows - 1) / windows;
  std::vector<char> taken(n, 0);
  std::vector<int> rows;
  for (int c = 0; c < n && static_cast<int>(rows.size()) < size; ++c) {
    const int centre = order[c];
    if (taken[centre]) continue;
    const int want = std::min(per_window, size - static_cast<int>(rows.size()));
    const std::vector<int> nearest = nearest_of(centre, std::min(n - 1, 4 * want));
    int added = 0;
    auto take = [&](int row) {
      if (taken[row] || added >= want) return;
      taken[row] = 1;
      rows.push_back(row);
      ++added;
    };
    take(centre);
    for (size_t p = 0; p < nearest.size() && added < want; ++p) take(nearest[p]);
  }
  std::sort(rows.begin(), rows.end());
  return rows;
}

std::vector<int> SubsampleFor(const MarginalLikelihood& likelihood, const Kernel& kernel, int size,
                              double max_mean_neighbours, std::uint64_t seed) {
  const int n = likelihood.num_samples();
  const int windows = WindowsFor(n, kernel, size, max_mean_neighbours);
  if (windows == 0) return SeededSubsample(n, size, seed);
  return DensityPreservingSubsample(likelihood, kernel, size, windows, seed);
}

std::vector<std::vector<int>> GroupMembers(const std::vector<int>& groups) {
  std::vector<int> ids = groups;
  std::sort(ids.begin(), ids.end());
  ids.erase(std::unique(ids.begin(), ids.end()), ids.end());
  std::vector<std::vector<int>> members(ids.size());
  for (size_t i = 0; i < groups.size(); ++i) {
    const size_t g =
        static_cast<size_t>(std::lower_bound(ids.begin(), ids.end(), groups[i]) - ids.begin());
    members[g].push_back(static_cast<int>(i));
  }
  return members;
}

std::vector<int> SeededGroupSubsample(const std::vector<int>& groups, int size,
                                      std::uint64_t seed) {
  const std::vector<std::vector<int>> members = GroupMembers(groups);
  std::vector<int> order(members.size());
  std::iota(order.begin(), order.end(), 0);
  std::mt19937_64 rng(seed);
  std::shuffle(order.begin(), order.end(), rng);
  std::vector<int> rows;
  for (int g : order) {
    if (static_cast<int>(rows.size()) >= size) break;
    rows.insert(rows.end(), members[g].begin(), members[g].end());
  }
  std::sort(rows.begin(), rows.end());
  return rows;
}

std::vector<int> HyperparameterSubsample(int n, int size, std::uint64_t seed) {
  return SeededSubsample(n, size, seed ^ 0x5bd1e995u);
}

Eigen::MatrixXd SelectRows(const Eigen::MatrixXd& m, const std::vector<int>& rows) {
  Eigen::MatrixXd out(static_cast<Eigen::Index>(rows.size()), m.cols());
  for (size_t r = 0; r < rows.size(); ++r) out.row(static_cast<Eigen::Index>(r)) = m.row(rows[r]);
  return out;
}

void LikelihoodRows(const MarginalLikelihood& likelihood, const std::vector<int>& rows,
                    Eigen::MatrixXd* inputs, Eigen::MatrixXd* outputs) {
  if (!likelihood.samples_on_ranks()) {
    *inputs = SelectRows(likelihood.kernel_matrix().inputs(), rows);
    *outputs = SelectRows(likelihood.outputs(), rows);
    return;
  }
  Eigen::MatrixXd read;
  GatherRankRows(likelihood.rank_samples(), std::vector<long long>(rows.begin(), rows.end()),
                 inputs, &read);
  *outputs = read.rowwise() - likelihood.output_offset();  // as the likelihood's are centred
}

void CapRadiusByAllSamples(const MarginalLikelihood& likelihood, const Kernel& kernel,
                           HyperparameterFit::Options* options) {
  if (!kernel.IsCompact() || options->max_support_radius > 0.0 ||
      options->max_mean_neighbours <= 0.0)
    return;
  const double radius =
      likelihood.samples_on_ranks()
          ? RadiusForNeighbours(likelihood.rank_samples(), kernel, options->max_mean_neighbours)
          : RadiusForNeighbours(likelihood.kernel_matrix().inputs(), kernel,
                                options->max_mean_neighbours);
  options->max_support_radius = std::max(radius, kernel.support_radius());
}

namespace {

// Fits *kernel on the samples `rows` of `likelihood` (gathered where they live) at `leverage` (one
// per row) under the radius cap of all samples, by the likelihood `make` builds of their inputs
// and outputs, then sets it in `likelihood`; `rows_name` names the rows in a failure, and
// `fit_note` is added to the fit's message.
bool FitOnRows(MarginalLikelihood* likelihood, const std::vector<int>& rows,
               const Eigen::VectorXd& leverage, HyperparameterFit::Options options,
               const char* rows_name, const std::string& fit_note,
               const std::function<std::unique_ptr<Likelihood>(const Eigen::MatrixXd&,
                                                               const Eigen::MatrixXd&)>& make,
               Kernel* kernel, HyperparameterFit::Summary* summary) {
  CapRadiusByAllSamples(*likelihood, *kernel, &options);
  Eigen::MatrixXd inputs, outputs;
  LikelihoodRows(*likelihood, rows, &inputs, &outputs);
  const std::unique_ptr<Likelihood> on_rows = make(inputs, outputs);
  const bool ok = HyperparameterFit(options).Fit(on_rows.get(), leverage, kernel, summary);
  summary->message += fit_note;
  if (!ok) return false;
  std::string error;
  if (!likelihood->SetKernel(*kernel, &error)) {
    summary->message = std::string("the kernel fitted on the ") + rows_name +
                       " does not fit all samples: " + error;
    return false;
  }
  return true;
}

// The exact GP on rows of `likelihood` (dense for the full-scale model, whose hyperparameter
// gradient does not exist).
std::function<std::unique_ptr<Likelihood>(const Eigen::MatrixXd&, const Eigen::MatrixXd&)>
ExactLikelihood(const MarginalLikelihood& likelihood, LikelihoodOptions options,
                const Kernel& kernel) {
  if (likelihood.is_full_scale()) options.solver = SolverType::kDense;
  return [&likelihood, options, kernel](const Eigen::MatrixXd& inputs,
                                        const Eigen::MatrixXd& outputs) {
    return std::make_unique<MarginalLikelihood>(inputs, outputs, kernel, likelihood.modulation(),
                                                options);
  };
}

}  // namespace

bool FitHyperparametersOnRows(MarginalLikelihood* likelihood,
                              const LikelihoodOptions& likelihood_options,
                              const std::vector<int>& rows, const Eigen::VectorXd& leverage,
                              HyperparameterFit::Options options, Kernel* kernel,
                              HyperparameterFit::Summary* summary) {
  const int size = static_cast<int>(rows.size());
  Eigen::VectorXd sub_leverage(size);
  for (int k = 0; k < size; ++k) sub_leverage[k] = leverage[rows[k]];
  if (!FitOnRows(likelihood, rows, sub_leverage, options, "subsample", "",
                 ExactLikelihood(*likelihood, likelihood_options, *kernel), kernel, summary))
    return false;
  summary->message += " (on a subsample of " + std::to_string(size) + " of " +
                      std::to_string(likelihood->num_samples()) + " samples)";
  return true;
}

bool FitOnInliers(MarginalLikelihood* likelihood, const LikelihoodOptions& likelihood_options,
                  const Eigen::VectorXd& leverage, int exact_up_to,
                  HyperparameterFit::Options options, Kernel* kernel,
                  HyperparameterFit::Summary* summary) {
  std::vector<int> rows;
  for (Eigen::Index i = 0; i < leverage.size(); ++i)
    if (leverage[i] > 0.5) rows.push_back(static_cast<int>(i));
  const int size = static_cast<int>(rows.size());
  const Eigen::VectorXd ones = Eigen::VectorXd::Ones(size);
  if (exact_up_to <= 0 || size <= exact_up_to) {
    return FitOnRows(likelihood, rows, ones, options, "inliers", "",
                     ExactLikelihood(*likelihood, likelihood_options, *kernel), kernel, summary);
  }
  VecchiaOptions vecchia = likelihood_options.vecchia;
  vecchia.threads = likelihood_options.threads;
  if (!vecchia.should_stop) vecchia.should_stop = options.should_stop;
  const Kernel start = *kernel;
  const Modulation modulation = likelihood->modulation();
  auto nearest_neighbour = [&](const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs) {
    return std::unique_ptr<Likelihood>(
        std::make_unique<VecchiaLikelihood>(inputs, outputs, start, modulation, vecchia));
  };
  return FitOnRows(likelihood, rows, ones, options, "inliers",
                   " (nearest-neighbour likelihood on all " + std::to_string(size) + " inliers)",
                   nearest_neighbour, kernel, summary);
}

}  // namespace internal
}  // namespace levgp
