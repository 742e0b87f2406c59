#include "levgp/optim/robust_start.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <memory>
#include <numeric>
#include <random>
#include <sstream>

#include "kernels/neighbour_median.h"
#include "kernels/parallel.h"
#include "levgp/kernels/neighbour_search.h"
#include "levgp/linalg/dense_cholesky.h"
#include "levgp/optim/groups.h"
#include "optim/flag_scores.h"
#include "optim/local_predictive.h"
#include "optim/progress_hooks.h"
#include "optim/subsample.h"

namespace levgp {
namespace {

using internal::GroupScores;
using internal::GroupSpread;
using internal::LocalSpread;
using internal::LocalSpreadOnRanks;
using internal::Median;
using internal::NormalCdf;
using internal::ResidualSpread;
using internal::Scores;
using internal::Trim;

constexpr double kMadToSd = 1.482602218505602;  // 1 / Phi^-1(3/4)

bool IsFixed(const HyperparameterFit::Options& options, const std::string& name) {
  return std::find(options.fixed.begin(), options.fixed.end(), name) != options.fixed.end();
}

// The mean over the outputs of RobustStandardDeviation^2 of each: the robust start's scale.
double RobustScale2(const Eigen::MatrixXd& y) {
  double scale2 = 0.0;
  for (Eigen::Index o = 0; o < y.cols(); ++o)
    scale2 += std::pow(RobustStandardDeviation(y.col(o)), 2) / y.cols();
  return scale2;
}

// Median's value for the outputs on the ranks minus `offset` (and as |... - centre| when centre
// is given), from the order statistics there: the same two middle values Median takes.
std::vector<double> MediansOnRanks(const RankSamples& samples, const std::vector<double>& offset,
                                   const std::vector<double>& centre) {
  const long long middle = samples.n / 2;
  std::vector<double> median = OutputOrderStatistics(samples, middle, offset, centre);
  if (samples.n % 2 == 0) {
    const std::vector<double> below = OutputOrderStatistics(samples, middle - 1, offset, centre);
    for (size_t o = 0; o < median.size(); ++o) median[o] = 0.5 * (median[o] + below[o]);
  }
  return median;
}

// RobustScale2 of the outputs on the ranks minus `offset_row` (the likelihood's centred outputs).
double RobustScale2OnRanks(const RankSamples& samples, const Eigen::RowVectorXd& offset_row) {
  const int m = samples.outputs;
  if (samples.n < 2) return 1.0;
  const std::vector<double> offset(offset_row.data(), offset_row.data() + offset_row.size());
  const std::vector<double> median = MediansOnRanks(samples, offset, {});
  const std::vector<double> deviation = MediansOnRanks(samples, offset, median);
  std::vector<double> squares;
  double scale2 = 0.0;
  for (int o = 0; o < m; ++o) {
    double sd = kMadToSd * deviation[o];
    if (!(sd > 0.0 && std::isfinite(sd))) {
      // RobustStandardDeviation's fallback, the standard deviation.
      if (squares.empty()) squares = OutputSquaredDeviations(samples, offset_row);
      sd = std::sqrt(squares[o] / (samples.n - 1.0));
      if (!(sd > 0.0 && std::isfinite(sd))) sd = 1.0;
    }
    scale2 += std::pow(sd, 2) / m;
  }
  return scale2;
}

}  // namespace

double RobustStandardDeviation(const Eigen::VectorXd& values) {
  const Eigen::Index n = values.size();
  if (n < 2) return 1.0;
  std::vector<double> v(values.data(), values.data() + n);
  const double median = Median(v);
  for (double& x : v) x = std::abs(x - median);
  const double mad = kMadToSd * Median(v);
  if (mad > 0.0 && std::isfinite(mad)) return mad;
  const double mean = values.mean();
  const double sd = std::sqrt((values.array() - mean).square().sum() / (n - 1.0));
  return sd > 0.0 && std::isfinite(sd) ? sd : 1.0;
}

namespace {

// The flag threshold the block residuals were tuned at (the normal law's 1e-4 quantile): below it
// a block score counts in proportion, so that the steps trim at trim_threshold by the
// leave-one-out score alone and by the block score only where it is gross. Fixed, not the flag
// threshold: a higher flag threshold for heavy-tailed clean tails must not let a blob of errors
// into the steps' fits (20 % blobs on the synthetic field: RMSE over the plain GP's 0.098 ->
// 0.177 when it followed the flag threshold to 4.8).
constexpr double kBlockReference = kNormalFlagThreshold;

// What Summary::flag_rule says of a flag threshold.
std::string FlagRule(double threshold, bool grouped) {
  std::ostringstream s;
  s << threshold << " robust sd";
  if (grouped) {
    s << " of the groups' normal scores against their own spread"
      << (threshold == kGroupFlagThreshold ? " (the normal law's 1e-4 quantile)" : " (given)");
  } else if (threshold == kFlagThreshold) {
    s << ": a Student-t clean law of 8 degrees of freedom at a false-alarm rate of 1e-3";
  } else {
    s << " (given)";
  }
  return s.str();
}

}  // namespace

double TrimmedNormalVariance(double threshold) {
  const double c = threshold;
  const double density = std::exp(-0.5 * c * c) / std::sqrt(2.0 * M_PI);
  return 1.0 - 2.0 * c * density / (2.0 * NormalCdf(c) - 1.0);
}

double LambdaForFalseAlarmRate(double rate) {
  const double z = TwoSidedNormalQuantile(rate);
  return 0.5 * z * z;
}

RobustStart::RobustStart() : RobustStart(Options()) {}

RobustStart::RobustStart(const Options& options)
    : RobustStart(options, HyperparameterFit::Options(), kDefaultHyperparameterSubsample,
                  FitControl()) {}

RobustStart::RobustStart(const Options& options, const HyperparameterFit::Options& fits,
                         int subsample, const FitControl& control)
    : options_(options), fits_(fits), subsample_(subsample), control_(control) {}

bool RobustStart::Options::IsValid(std::string* error) const {
  auto fail = [error](const std::string& what) {
    if (error) *error = what;
    return false;
  };
  if (!(trim_threshold > 0.5) || !std::isfinite(trim_threshold))
    return fail("trim_threshold must be finite and > 0.5");
  if (!(flag_threshold > 0.5) || !std::isfinite(flag_threshold))
    return fail("flag_threshold must be finite and > 0.5");
  if (!(group_flag_threshold > 0.5) || !std::isfinite(group_flag_threshold))
    return fail("group_flag_threshold must be finite and > 0.5");
  if (max_steps < 1) return fail("max_steps must be >= 1");
  if (!(max_trimmed_share >= 0.0 && max_trimmed_share < 0.5))
    return fail("max_trimmed_share must lie in [0, 0.5)");
  if (block_neighbours < 0) return fail("block_neighbours must be >= 0");
  if (local_scale_neighbours < 0) return fail("local_scale_neighbours must be >= 0");
  if (group_given < 1) return fail("group_given must be >= 1");
  if (!(settled_share >= 0.0 && settled_share < 1.0))
    return fail("settled_share must lie in [0, 1)");
  if (!(step_function_tolerance >= 0.0)) return fail("step_function_tolerance must be >= 0");
  return true;
}

std::string RobustStart::Summary::BriefReport() const {
  std::ostringstream s;
  s << "Robust start: " << (success ? "done" : "failed") << " (" << message << "), " << steps
    << " concentration step(s) on " << samples << " samples, trimmed per step [";
  for (size_t k = 0; k < trimmed_per_step.size(); ++k) s << (k ? " " : "") << trimmed_per_step[k];
  s << "], " << flagged << " flagged, noise x " << noise_correction << ", " << seconds << " s";
  if (!flag_rule.empty()) s << "; flags beyond " << flag_rule;
  if (final_refits > 0) {
    s << "; " << final_refits << " refit(s) on the final inliers (flags changed [";
    for (size_t k = 0; k < final_changed.size(); ++k) s << (k ? " " : "") << final_changed[k];
    s << "])";
  }
  if (!kernel_likelihoods.empty()) {
    s << "; kernel " << kernel_chosen << " (LML";
    for (const auto& [name, lml] : kernel_likelihoods) s << " " << name << " " << lml;
    s << ")";
  }
  return s.str();
}

VecchiaFit::Options VecchiaStepOptions(const RobustStart::Options& robust,
                                       const HyperparameterFit::Options& hyper,
                                       const FitControl& control,
                                       const LikelihoodOptions& likelihood) {
  VecchiaFit::Options fit;
  fit.vecchia = likelihood.vecchia;
  fit.vecchia.threads = likelihood.threads;
  fit.hyperparameter_fit = hyper;
  fit.flag_threshold = robust.flag_threshold;
  fit.group_flag_threshold = robust.group_flag_threshold;
  fit.local_scale_neighbours = robust.local_scale_neighbours;
  fit.max_rounds = robust.max_steps;
  fit.kernel_candidates = robust.kernel_candidates;
  fit.final_refit = robust.final_refit;
  fit.seed = control.seed;
  fit.should_stop = control.should_stop;
  fit.progress = internal::StepProgress(control.callback);
  return fit;
}

bool RobustStart::FitOnEverySample(MarginalLikelihood* likelihood, const LikelihoodOptions& options,
                                   Kernel start, Kernel* kernel, Eigen::VectorXd* inlier,
                                   Summary* summary) const {
  const int n = likelihood->num_samples();
  Eigen::MatrixXd gathered_inputs, gathered_outputs;
  if (likelihood->samples_on_ranks()) {
    // n (d + m) values on rank 0, a small part of what the factorisations hold on every rank.
    std::vector<long long> rows(static_cast<size_t>(n));
    std::iota(rows.begin(), rows.end(), 0LL);
    GatherRankRows(likelihood->rank_samples(), rows, &gathered_inputs, &gathered_outputs);
    if (likelihood->output_offset().size() == gathered_outputs.cols())
      gathered_outputs.rowwise() -= likelihood->output_offset();
  }
  const bool gathered = likelihood->samples_on_ranks();
  const Eigen::MatrixXd& inputs = gathered ? gathered_inputs : likelihood->kernel_matrix().inputs();
  const Eigen::MatrixXd& outputs = gathered ? gathered_outputs : likelihood->outputs();
  VecchiaFit::Options fit = VecchiaStepOptions(options_, fits_, control_, options);
  // The sparse path's own cap, so that the kernel handed back factorises as the subsampled one did.
  internal::CapRadiusByAllSamples(*likelihood, start, &fit.hyperparameter_fit);
  fit.correct_noise = options_.correct_noise;
  summary->on_every_sample = true;
  summary->flag_rule = FlagRule(options_.flag_threshold, false);
  summary->samples = n;
  // The kernel handed back is the final inliers' own fit (VecchiaFit's final refit), uncorrected.
  summary->noise_correction = 1.0;
  Eigen::VectorXd leverage;
  if (!VecchiaFit(fit).Fit(inputs, outputs, likelihood->modulation(), &start, &leverage,
                           &summary->vecchia)) {
    summary->cancelled = summary->vecchia.cancelled;
    summary->message = summary->vecchia.message;
    return false;
  }
  const VecchiaFit::Summary& v = summary->vecchia;
  summary->steps = static_cast<int>(v.rounds.size());
  summary->flagged = v.flagged;
  summary->scores = v.scores;
  summary->fits = v.hyperparameters;
  for (const VecchiaFit::Round& round : v.rounds)
    summary->trimmed_per_step.push_back(round.flagged);
  for (const VecchiaFit::KernelScore& score : v.kernel_scores)
    summary->kernel_likelihoods.emplace_back(score.name, score.log_marginal_likelihood);
  summary->kernel_chosen = start.Name();
  summary->final_refits = v.final_refits;
  std::string error;
  if (!likelihood->SetKernel(start, &error)) {
    summary->message = "the kernel of the every-sample steps does not fit the solver: " + error;
    return false;
  }
  *kernel = start;
  *inlier = leverage;
  summary->message = "steps on every sample (nearest-neighbour likelihood): " + v.message;
  return true;
}

namespace {

// Residuals of every sample of a likelihood from the inliers: leave one out, and leave the
// sample's block of nearest inliers out (a cluster of errors hides from the first). With groups:
// each group's distance and degrees of freedom instead.
struct Residuals {
  Eigen::MatrixXd single, block;
  Eigen::VectorXd group, dof;
};

// A fresh start of the steps' fits: `family`'s kernel type and length scale, the signal variance
// at `scale2` (a robust scale of the outputs) and the noise at a tenth of it, unless fixed.
Kernel FreshStart(const HyperparameterFit::Options& fit, const Kernel& family, double scale2) {
  Kernel start = family;
  if (!IsFixed(fit, "g2")) start.set_signal_variance(scale2);
  if (!IsFixed(fit, "w2")) start.set_noise_variance(0.1 * scale2);
  return start;
}

// The rows with label 1 (inliers) among the first `size`.
std::vector<int> Kept(const Eigen::VectorXd& label, int size) {
  std::vector<int> kept;
  for (int i = 0; i < size; ++i)
    if (label[i] > 0.5) kept.push_back(i);
  return kept;
}

// One call of RobustStart::Fit past its checks: the state its steps share, and a method per step
// (Prepare, then Concentrate, CompareKernels, ReweightGroups, FinalFlags, FinalRefit). A step
// that returns false ends the fit: error() says why, or summary->cancelled is set.
class Concentration {
 public:
  Concentration(const RobustStart::Options& options, const HyperparameterFit::Options& fits,
                int subsample, const FitControl& control,
                const LikelihoodOptions& likelihood_options, const std::vector<int>& groups,
                MarginalLikelihood* likelihood, RobustStart::Summary* summary,
                std::chrono::steady_clock::time_point started, const Kernel& family,
                const Kernel& current)
      : options_(options),
        fits_(fits),
        subsample_(subsample),
        control_(control),
        progress_(internal::StepProgress(control.callback)),
        groups_(groups),
        likelihood_options_(likelihood_options),
        likelihood_(likelihood),
        summary_(summary),
        started_(started),
        n_(likelihood->num_samples()),
        threshold_(options.trim_threshold),
        grouped_(!groups.empty()),
        on_ranks_(likelihood->samples_on_ranks()),
        correction_(options.correct_noise && !grouped_ ? 1.0 / TrimmedNormalVariance(threshold_)
                                                       : 1.0),
        flag_(grouped_ ? options.group_flag_threshold : options.flag_threshold),
        local_(options.local_scale_neighbours),
        family_(family),
        current_(current) {}

  // The steps' (sub)sample, its likelihood and the local spread's searches, from `current` (the
  // robust scales' start) and `family` (the kernel whose type and length scale fresh starts take),
  // both given to the constructor.
  void Prepare();
  // The concentration steps from the current kernel and inliers.
  bool Concentrate();
  // Options::kernel_candidates, each fitted on the last step's inliers; on a switch the steps
  // again from the chosen one, whose length scale family takes from `start`.
  bool CompareKernels(const Kernel& start);
  // With groups: the kernel refitted on every group within the flag threshold.
  bool ReweightGroups();
  // The final inliers at the final kernel, on all samples.
  bool FinalFlags();
  // Options::final_refit: the inliers' own model and the flags recomputed under it.
  bool FinalRefit();

  const Kernel& kernel() const { return current_; }
  const Eigen::VectorXd& flags() const { return final_in_; }
  const std::string& error() const { return error_; }

 private:
  const std::vector<std::vector<int>>& MembersOf(Eigen::Index samples) const {
    return samples == size_ ? members_steps_ : members_all_;
  }
  // True (and summary->cancelled) when the caller asked to stop.
  bool StopAsked() {
    if (!control_.should_stop || !control_.should_stop()) return false;
    summary_->cancelled = true;
    return true;
  }
  bool ComputeResiduals(MarginalLikelihood* target, const Kernel& at, const Eigen::VectorXd& in,
                        Residuals* z);
  Eigen::VectorXd GroupLabels(const Residuals& z, const Eigen::VectorXd& in, double cutoff,
                              Eigen::VectorXd* scores, bool final);
  Eigen::VectorXd Labels(const Residuals& z, const Eigen::VectorXd& in, double cutoff,
                         Eigen::VectorXd* scores = nullptr);
  bool FitOn(const std::vector<int>& kept, const std::vector<Kernel>& starts, Kernel* fitted,
             HyperparameterFit::Summary* fit);

  const RobustStart::Options& options_;
  const HyperparameterFit::Options& fits_;
  const int subsample_;
  const FitControl& control_;
  const std::function<void(int, int, double)> progress_;
  const std::vector<int>& groups_;
  const LikelihoodOptions& likelihood_options_;
  MarginalLikelihood* const likelihood_;
  RobustStart::Summary* const summary_;
  const std::chrono::steady_clock::time_point started_;
  std::string error_;
  const int n_;
  const double threshold_;
  const bool grouped_, on_ranks_;
  const double correction_;
  const double flag_;
  const int local_;

  Kernel family_;
  bool restarted_ = false;
  Kernel current_;
  bool subsampled_ = false;
  int size_ = 0;
  std::vector<std::vector<int>> members_steps_, members_all_;
  Eigen::MatrixXd step_inputs_, step_outputs_;
  HyperparameterFit::Options fit_options_;
  LikelihoodOptions step_options_;
  std::unique_ptr<MarginalLikelihood> owned_;
  MarginalLikelihood* steps_likelihood_ = nullptr;
  // The neighbours of the local spread, on the steps' samples and on all samples.
  std::unique_ptr<RadiusSearch> near_steps_, near_all_;
  std::string spread_error_;  // set when the ranks could not give the local spread
  // The returned flags' scores are measured against GroupSpread. Once `calibration_` is frozen,
  // the flags take its rescaling and spread instead of their own.
  struct {
    double scale = 0.0, spread = 0.0;
    bool frozen = false;
  } calibration_;
  Eigen::VectorXd in_;
  Residuals z_;
  bool converged_ = false;
  Eigen::VectorXd final_in_;
  Eigen::VectorXd given_;  // the inliers the final scores condition on
};

void Concentration::Prepare() {
  // Both empty when the samples live on the ranks: what is read of them is read there.
  const Eigen::MatrixXd& inputs = likelihood_->kernel_matrix().inputs();
  const Eigen::MatrixXd& outputs = likelihood_->outputs();
  // The concentration steps run on a seeded subsample above subsample_ samples.
  subsampled_ = subsample_ > 0 && n_ > subsample_;
  const std::uint64_t subsample_seed = control_.seed ^ 0x9e3779b97f4a7c15ULL;
  const std::vector<int> rows =
      !subsampled_ ? std::vector<int>()
      : grouped_   ? internal::SeededGroupSubsample(groups_, subsample_, subsample_seed)
                   : internal::SubsampleFor(*likelihood_, current_, subsample_,
                                            fits_.max_mean_neighbours, subsample_seed);
  size_ = subsampled_ ? static_cast<int>(rows.size()) : n_;
  // The groups of the steps' samples and of all samples.
  std::vector<int> step_groups;
  if (grouped_ && subsampled_) {
    for (int row : rows) step_groups.push_back(groups_[row]);
  } else if (grouped_) {
    step_groups = groups_;
  }
  members_steps_ = grouped_ ? internal::GroupMembers(step_groups) : std::vector<std::vector<int>>();
  members_all_ = grouped_ && subsampled_ ? internal::GroupMembers(groups_) : members_steps_;
  summary_->samples = size_;
  step_inputs_ = inputs;
  step_outputs_ = outputs;
  if (subsampled_) internal::LikelihoodRows(*likelihood_, rows, &step_inputs_, &step_outputs_);
  fit_options_ = fits_;
  if (control_.should_stop) fit_options_.should_stop = control_.should_stop;
  fit_options_.function_tolerance =
      std::max(fit_options_.function_tolerance, options_.step_function_tolerance);
  if (subsampled_) internal::CapRadiusByAllSamples(*likelihood_, current_, &fit_options_);

  // The full-scale model has no hyperparameter gradients: its hyperparameters are those of the
  // exact GP on the (sub)sample.
  step_options_ = likelihood_options_;
  if (likelihood_->is_full_scale()) step_options_.solver = SolverType::kDense;
  steps_likelihood_ = likelihood_;
  if (subsampled_) {
    owned_ = std::make_unique<MarginalLikelihood>(step_inputs_, step_outputs_, current_,
                                                  likelihood_->modulation(), step_options_);
    steps_likelihood_ = owned_.get();
  }
  summary_->flag_rule = FlagRule(flag_, grouped_);
  if (!grouped_) near_steps_ = std::make_unique<RadiusSearch>(step_inputs_);
  if (subsampled_ && !grouped_ && !on_ranks_) near_all_ = std::make_unique<RadiusSearch>(inputs);
  in_ = Eigen::VectorXd::Ones(size_);
}

bool Concentration::ComputeResiduals(MarginalLikelihood* target, const Kernel& at,
                                     const Eigen::VectorXd& in, Residuals* z) {
  // The passes return NaN once the likelihood's stop request is seen.
  auto stopped = [&] { return summary_->cancelled = target->StopRequested(); };
  if (!target->SetKernel(at, &error_)) return false;
  if (grouped_) {
    z->group =
        GroupResidualsFromInliers(*target, in, MembersOf(in.size()), options_.group_given, &z->dof);
    return !stopped();
  }
  LikelihoodEvaluation evaluation;
  if (!target->Evaluate(in, false, false, &evaluation, &error_)) {
    stopped();
    return false;
  }
  z->single = ResidualsFromInliers(*target, in);
  if (stopped()) return false;
  if (options_.block_neighbours > 0)
    z->block = BlockResidualsFromInliers(*target, in, options_.block_neighbours);
  if (stopped()) return false;
  return z->single.allFinite() && !z->block.array().isInf().any();
}

// final: the returned flags, whose scores are measured against GroupSpread.
Eigen::VectorXd Concentration::GroupLabels(const Residuals& z, const Eigen::VectorXd& in,
                                           double cutoff, Eigen::VectorXd* scores, bool final) {
  const std::vector<std::vector<int>>& members = MembersOf(in.size());
  std::vector<bool> group_in(members.size());
  for (size_t g = 0; g < members.size(); ++g) group_in[g] = in[members[g].front()] > 0.5;
  double scale = final && calibration_.frozen ? calibration_.scale : 0.0;
  Eigen::VectorXd score = GroupScores(z.group, z.dof, group_in, &scale);
  if (final) {
    if (!calibration_.frozen) {
      calibration_.scale = scale;
      calibration_.spread = GroupSpread(score, flag_);
    }
    score /= calibration_.spread;
  }
  const Eigen::VectorXd kept = Trim(score, cutoff, options_.max_trimmed_share);
  Eigen::VectorXd label(in.size());
  if (scores) scores->resize(in.size());
  for (size_t g = 0; g < members.size(); ++g) {
    for (int i : members[g]) {
      label[i] = kept[static_cast<Eigen::Index>(g)];
      if (scores) (*scores)[i] = score[static_cast<Eigen::Index>(g)];
    }
  }
  return label;
}

// Labels from the residuals z of the current inliers `in`: 1 within `cutoff` robust standard
// deviations (trim_threshold for the next step's inliers, flag_threshold for the flags) by both
// residuals, each measured against its own spread over the inliers. *scores: the larger of the
// two scores.
Eigen::VectorXd Concentration::Labels(const Residuals& z, const Eigen::VectorXd& in, double cutoff,
                                      Eigen::VectorXd* scores) {
  if (grouped_) return GroupLabels(z, in, cutoff, scores, scores != nullptr);
  Eigen::VectorXd score = Scores(z.single, ResidualSpread(z.single, in, threshold_));
  // The flags (not the steps' trims, which only choose the samples the kernel is fitted on)
  // against the local spread of the leave-one-out scores: a cluster of errors predicts itself
  // under leave-one-out, so it cannot raise its own neighbourhood's spread.
  const bool all = score.size() != size_;
  const Eigen::VectorXd factor =
      cutoff < flag_     ? Eigen::VectorXd::Ones(score.size())
      : all && on_ranks_ ? LocalSpreadOnRanks(*likelihood_, score, local_, in, &spread_error_)
                         : LocalSpread(score, all ? *near_all_ : *near_steps_, local_,
                                       likelihood_options_.threads, in);
  if (z.block.size() > 0) {
    // The block residual trims only at the flag threshold: trimming at 2.5 by both would leave
    // out twice the clean samples that TrimmedNormalVariance corrects the noise for, which
    // flagged more clean ones (10 % outliers from another field: RMSE 0.237 -> 0.27).
    const double ratio = cutoff / std::max(cutoff, kBlockReference);
    const Eigen::VectorXd block = Scores(z.block, ResidualSpread(z.block, in, threshold_));
    for (Eigen::Index i = 0; i < score.size(); ++i)
      if (std::isfinite(block[i])) score[i] = std::max(score[i], ratio * block[i]);
  }
  score = score.cwiseQuotient(factor);
  Eigen::VectorXd label = Trim(score, cutoff, options_.max_trimmed_share);
  if (scores) *scores = std::move(score);
  return label;
}

// Maximum likelihood of `starts` on the inliers `kept` of the (sub)sample: the best candidate and
// its fit summary.
bool Concentration::FitOn(const std::vector<int>& kept, const std::vector<Kernel>& starts,
                          Kernel* fitted, HyperparameterFit::Summary* fit) {
  MarginalLikelihood inliers(internal::SelectRows(step_inputs_, kept),
                             internal::SelectRows(step_outputs_, kept), starts.front(),
                             likelihood_->modulation(), step_options_);
  bool have = false;
  for (const Kernel& start : starts) {
    HyperparameterFit::Summary trial;
    Kernel candidate = start;
    if (!inliers.SetKernel(start, &error_)) return false;
    if (!HyperparameterFit(fit_options_)
             .Fit(&inliers, Eigen::VectorXd::Ones(kept.size()), &candidate, &trial)) {
      if (have) continue;
      error_ = trial.message;
      return false;
    }
    if (!have || trial.final_log_marginal_likelihood > fit->final_log_marginal_likelihood) {
      *fit = trial;
      *fitted = candidate;
    }
    have = true;
    if (trial.cancelled) break;
  }
  return true;
}

bool Concentration::Concentrate() {
  converged_ = false;
  for (int step = 0; step < options_.max_steps; ++step) {
    if (StopAsked()) return false;
    if (!ComputeResiduals(steps_likelihood_, current_, in_, &z_)) return false;
    const Eigen::VectorXd next = Labels(z_, in_, threshold_);
    if (progress_) {
      progress_(step, static_cast<int>(size_ - next.sum()),
                std::chrono::duration<double>(std::chrono::steady_clock::now() - started_).count());
    }
    const int changed = static_cast<int>((next - in_).cwiseAbs().sum());
    if (step > 0 && changed <= std::max(1.0, options_.settled_share * size_)) {
      converged_ = true;
      break;
    }
    in_ = next;
    summary_->trimmed_per_step.push_back(static_cast<int>(size_ - in_.sum()));
    const std::vector<int> kept = Kept(in_, size_);
    // Maximum likelihood on the inliers alone: the trimmed samples must not even form a second GP
    // of the same kernel, or their squares pull the signal variance up again. Two starts: the
    // last kernel, which outliers may have shaped (a fit from it once stayed at a noise of 12
    // where the inliers' was 0.01), and the robust scales of the inliers; the better likelihood
    // on the same samples wins. (Only the last kernel from the third step on saves a third of the
    // time at n = 808, but it moved the noise of clean 200-sample fields by up to 1.5x in either
    // direction.) After a kernel switch the current kernel was fitted on trimmed inliers already:
    // it is the only start (a second one cost 30 % of a 7,800-sample Walker Lake fit).
    std::vector<Kernel> starts;
    if (!restarted_) {
      starts.push_back(
          FreshStart(fits_, family_, RobustScale2(internal::SelectRows(step_outputs_, kept))));
    }
    if (step > 0 || restarted_) starts.push_back(current_);
    HyperparameterFit::Summary fit;
    Kernel fitted = current_;
    if (!FitOn(kept, starts, &fitted, &fit)) return false;
    summary_->fits.push_back(fit);
    ++summary_->steps;
    if (fit.cancelled) {
      summary_->cancelled = true;
      return false;
    }
    // The trimmed likelihood sees only residuals within the threshold, so its noise is too small
    // by TrimmedNormalVariance: correct it before it decides the next trim.
    if (!IsFixed(fits_, "w2")) fitted.set_noise_variance(fitted.noise_variance() * correction_);
    current_ = fitted;
  }
  return true;
}

bool Concentration::CompareKernels(const Kernel& start_kernel) {
  if (options_.kernel_candidates.empty() || summary_->fits.empty()) return true;
  // Each candidate fitted on the inliers the last step was fitted on, from the current
  // hyperparameters (the trimmed fits' uncorrected noise): the likelihoods compare on the same
  // samples with as many hyperparameters each.
  const std::vector<int> kept = Kept(in_, size_);
  double best = summary_->fits.back().final_log_marginal_likelihood;
  summary_->kernel_likelihoods.emplace_back(current_.Name(), best);
  Kernel chosen = current_;
  bool switched = false;
  for (const Kernel& type : options_.kernel_candidates) {
    Kernel start = type;
    start.set_signal_variance(current_.signal_variance());
    start.set_noise_variance(current_.noise_variance() / correction_);
    if (!type.IsCompact() && !current_.IsCompact())
      start.set_length_scale2(current_.length_scale2());
    if (type.IsCompact() && current_.IsCompact())
      start.set_support_radius(current_.support_radius());
    start.set_input_scales(current_.input_scales());
    Kernel fitted = start;
    HyperparameterFit::Summary fit;
    if (!FitOn(kept, {start}, &fitted, &fit)) return false;
    if (fit.cancelled) {
      summary_->cancelled = true;
      return false;
    }
    summary_->kernel_likelihoods.emplace_back(fitted.Name(), fit.final_log_marginal_likelihood);
    if (fit.final_log_marginal_likelihood > best) {
      best = fit.final_log_marginal_likelihood;
      chosen = fitted;
      if (!IsFixed(fits_, "w2")) chosen.set_noise_variance(chosen.noise_variance() * correction_);
      switched = true;
    }
  }
  summary_->kernel_chosen = chosen.Name();
  if (!switched) return true;
  // The inliers were trimmed by the start's kernel: let the chosen one trim its own.
  family_ = chosen;
  family_.set_length_scale2(start_kernel.length_scale2());
  current_ = chosen;
  restarted_ = true;
  return Concentrate();
}

bool Concentration::ReweightGroups() {
  if (!grouped_ || !options_.group_reweight || summary_->fits.empty()) return true;
  // The reweighting step: the kernel refitted on every group within the flag threshold. The
  // steps' fits saw only groups within trim_threshold, and where clean groups have heavier
  // tails than chi-square that trims clean ones too and shrinks the noise (2,000 navigation
  // trajectories: w2 0.039 against the oracle's 0.093), which flags more clean groups again.
  if (!ComputeResiduals(steps_likelihood_, current_, in_, &z_)) return false;
  const Eigen::VectorXd wide = Labels(z_, in_, flag_);
  HyperparameterFit::Summary fit;
  Kernel fitted = current_;
  if (!FitOn(Kept(wide, size_), {current_}, &fitted, &fit)) return false;
  summary_->fits.push_back(fit);
  if (fit.cancelled) {
    summary_->cancelled = true;
    return false;
  }
  current_ = fitted;
  in_ = wide;
  converged_ = false;
  return true;
}

// Without a subsample the converged loop has just computed the final inliers' residuals
// (otherwise one more residual pass does); with one, a pass at g = 1 and one from its inliers,
// so that a cluster of outliers that hid each other at g = 1 shows in the second.
// With groups, concentration passes at the final kernel until the inliers settle: group
// passes are cheap (2 s on 10,000 samples), and at 30 % outlier trajectories from one other
// map those kept by the first pass predict each other (recall 0.35 after one pass). They trim
// at trim_threshold first, then at the flags' own rule (flag_threshold against GroupSpread),
// so that the final scores condition on every group that is not flagged: conditioning on
// the groups within trim_threshold alone leaves the clean groups of hard regions out, and
// their neighbours then look like outliers (2,000 navigation trajectories, 10 % other-map:
// recall at precision 0.9 of the final scores 0.65, against 0.77 given the flags' inliers
// and 0.84 given the true ones).
bool Concentration::FinalFlags() {
  if (!subsampled_ && !grouped_) {
    if (!converged_ && !ComputeResiduals(likelihood_, current_, in_, &z_)) return false;
    final_in_ = Labels(z_, in_, flag_, &summary_->scores);
    given_ = in_;
  } else {
    Eigen::VectorXd kept = subsampled_ ? Eigen::VectorXd::Ones(n_) : in_;
    if (!ComputeResiduals(likelihood_, current_, kept, &z_)) return false;
    const int passes = grouped_ ? options_.max_steps : 1;
    for (int pass = 0; pass < passes; ++pass) {
      if (StopAsked()) return false;
      const Eigen::VectorXd next = Labels(z_, kept, threshold_);
      const int changed = static_cast<int>((next - kept).cwiseAbs().sum());
      kept = next;
      if (!ComputeResiduals(likelihood_, current_, kept, &z_)) return false;
      if (pass > 0 && changed <= std::max(1.0, options_.settled_share * n_)) break;
    }
    if (grouped_) {
      // One pass at the flags' rule (scores asked for: against GroupSpread) chooses the groups
      // the final scores condition on, and its calibration is kept for the final flags.
      // Repeated, it would let outlier groups back in that then predict each other (30 %
      // other-map trajectories: none flagged).
      if (StopAsked()) return false;
      Eigen::VectorXd scores;
      kept = Labels(z_, kept, flag_, &scores);
      calibration_.frozen = true;
      if (!ComputeResiduals(likelihood_, current_, kept, &z_)) return false;
    }
    final_in_ = Labels(z_, kept, flag_, &summary_->scores);
    given_ = kept;
  }
  error_ = spread_error_;
  return spread_error_.empty();
}

bool Concentration::FinalRefit() {
  // With groups the reweighting step is the refit on the groups within the flags: a refit on
  // every unflagged group and a recomputation of the flags let a bad group the flags missed
  // unflag the others (8 demonstrations, 2 rough ones: w2 0.009 -> 0.18 and both bad ones kept,
  // measured).
  if (!options_.final_refit || grouped_ || summary_->fits.empty()) return true;
  // The inliers' own model: the kernel refitted on the unflagged samples alone (every one of
  // them: FitOnInliers), at the fit's own tolerance and without a noise correction (trimming
  // at the flags cuts almost nothing of a normal law), then the flags recomputed under it; a
  // flag that changes triggers another refit, at most kFinalRefits in all, the last one always
  // on the last flags. The steps' kernel was fitted on the samples within trim_threshold and
  // corrected as if their residuals were normal, which real fields' are not.
  constexpr int kFinalRefits = 3;
  fit_options_.function_tolerance = fits_.function_tolerance;
  for (int refit = 0; refit < kFinalRefits; ++refit) {
    HyperparameterFit::Summary fit;
    Kernel fitted = current_;
    const bool fitted_ok = internal::FitOnInliers(likelihood_, step_options_, final_in_, subsample_,
                                                  fit_options_, &fitted, &fit);
    summary_->fits.push_back(fit);
    if (!fitted_ok) {
      error_ = fit.message;
      return false;
    }
    if (fit.cancelled) {
      summary_->cancelled = true;
      return false;
    }
    current_ = fitted;
    summary_->final_refits = refit + 1;
    summary_->noise_correction = 1.0;
    if (refit + 1 == kFinalRefits) break;
    // The same rule under the new kernel: the scores condition on the same inliers as before
    // (those within trim_threshold, without groups), so that samples just inside the flags
    // (the unflagged part of a cluster of errors) do not predict each other.
    if (!ComputeResiduals(likelihood_, current_, given_, &z_)) return false;
    Eigen::VectorXd scores;
    const Eigen::VectorXd next = Labels(z_, given_, flag_, &scores);
    if (!spread_error_.empty()) {
      error_ = spread_error_;
      return false;
    }
    const int changed = static_cast<int>((next - final_in_).cwiseAbs().sum());
    summary_->final_changed.push_back(changed);
    final_in_ = next;
    summary_->scores = std::move(scores);
    if (changed == 0) break;
  }
  return true;
}

}  // namespace

bool RobustStart::Fit(MarginalLikelihood* likelihood, const LikelihoodOptions& options,
                      Kernel* kernel, Eigen::VectorXd* inlier, Summary* summary,
                      const std::vector<int>& groups) const {
  const auto started = std::chrono::steady_clock::now();
  *summary = Summary();
  auto finish = [&](bool ok, const std::string& message) {
    summary->success = ok && !summary->cancelled;
    summary->message = summary->cancelled ? kCancelledMessage : message;
    summary->seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
    return summary->success;
  };
  std::string error;
  if (!options_.IsValid(&error)) return finish(false, "invalid options: " + error);
  if (subsample_ < 0) return finish(false, "invalid options: subsample must be >= 0");
  const int n = likelihood->num_samples();
  const bool grouped = !groups.empty();
  if (!CheckGroups(groups, n, &error)) return finish(false, error);
  const bool on_ranks = likelihood->samples_on_ranks();
  if (on_ranks && (grouped || subsample_ <= 0 || n <= subsample_)) {
    return finish(false,
                  "the robust start on samples that live on the ranks runs its steps on a "
                  "subsample, without groups: it needs more than `subsample` samples");
  }
  summary->noise_correction = options_.correct_noise && !grouped
                                  ? 1.0 / TrimmedNormalVariance(options_.trim_threshold)
                                  : 1.0;
  // Robust output scales: the signal variance starts at the MAD variance of the outputs, the noise
  // at a tenth of it; var(y) would carry the outliers' squares. Every step starts a fit from
  // these scales of its own inliers (and from the last step's kernel, keeping the better).
  const Kernel current = FreshStart(
      fits_, *kernel,
      on_ranks ? RobustScale2OnRanks(likelihood->rank_samples(), likelihood->output_offset())
               : RobustScale2(likelihood->outputs()));
  if (options_.on_every_sample && subsample_ > 0 && n > subsample_ && !grouped &&
      likelihood->is_sparse()) {
    const bool ok = FitOnEverySample(likelihood, options, current, kernel, inlier, summary);
    return finish(ok, summary->message);
  }
  Concentration run(options_, fits_, subsample_, control_, options, groups, likelihood, summary,
                    started, *kernel, current);
  run.Prepare();
  if (!run.Concentrate() || !run.CompareKernels(*kernel) || !run.ReweightGroups() ||
      !run.FinalFlags() || !run.FinalRefit())
    return finish(false, run.error());
  if (!likelihood->SetKernel(run.kernel(), &error)) return finish(false, error);
  *kernel = run.kernel();
  *inlier = run.flags();
  summary->flagged = static_cast<int>(n - run.flags().sum());
  return finish(true, "concentrated");
}

}  // namespace levgp
