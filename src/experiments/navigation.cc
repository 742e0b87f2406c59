#include "levgp/experiments/navigation.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <memory>
#include <numeric>
#include <random>
#include <set>

#include "experiments/experiment_util.h"
#include "kernels/enum_names.h"
#include "levgp/io/dataset_io.h"
#include "levgp/model/learner.h"

namespace levgp {

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kSparseBelow = 1.0 - 1e-3;
constexpr double kFlagBelow = 0.5;
const char* const kMetricNames[] = {"expected_reward",     "sparsity", "recall",
                                    "precision",           "seconds",  "trajectory_recall",
                                    "trajectory_precision"};
constexpr int kMetrics = 7;

double WrapAngle(double a) { return std::atan2(std::sin(a), std::cos(a)); }

double Clamp01(double v) { return std::min(1.0, std::max(0.0, v)); }

// Depth-first exhaustive search; returns the best discounted value from `state` with `depth` steps.
double BestValue(const RewardMap& reward, const UnicycleState& state, const UnicycleOptions& o,
                 int depth, double* first_v, double* first_w) {
  double best = -std::numeric_limits<double>::infinity();
  for (double v : o.linear_velocities) {
    for (double w : o.angular_velocities) {
      const UnicycleState next = StepUnicycle(state, v, w, o.dt);
      double value = reward(next.x, next.y);
      if (depth > 1) value += o.discount * BestValue(reward, next, o, depth - 1, nullptr, nullptr);
      if (value > best) {
        best = value;
        if (first_v) *first_v = v;
        if (first_w) *first_w = w;
      }
    }
  }
  return best;
}

UnicycleState RandomStart(std::mt19937_64* engine) {
  std::uniform_real_distribution<double> inner(0.1, 0.9), angle(-kPi, kPi);
  UnicycleState s;
  s.x = inner(*engine);
  s.y = inner(*engine);
  s.heading = angle(*engine);
  return s;
}

double Sparsity(const Eigen::VectorXd& leverage) {
  if (leverage.size() == 0) return 0.0;
  return static_cast<double>((leverage.array() < kSparseBelow).count()) / leverage.size();
}

}  // namespace

UnicycleState StepUnicycle(const UnicycleState& state, double v, double w, double dt) {
  UnicycleState next;
  next.heading = WrapAngle(state.heading + w * dt);
  next.x = Clamp01(state.x + v * dt * std::cos(next.heading));
  next.y = Clamp01(state.y + v * dt * std::sin(next.heading));
  return next;
}

RewardMap::RewardMap(const RandomField& field, int resolution) : values_(resolution, resolution) {
  for (int a = 0; a < resolution; ++a) {
    for (int b = 0; b < resolution; ++b) {
      const double x[2] = {a / (resolution - 1.0), b / (resolution - 1.0)};
      values_(a, b) = field.Evaluate(x);
    }
  }
}

RewardMap::RewardMap(const Eigen::MatrixXd& values) : values_(values) {}

double RewardMap::operator()(double x, double y) const {
  const Eigen::Index rows = values_.rows(), cols = values_.cols();
  const double u = Clamp01(x) * (rows - 1), t = Clamp01(y) * (cols - 1);
  const Eigen::Index a = std::min<Eigen::Index>(static_cast<Eigen::Index>(u), rows - 2);
  const Eigen::Index b = std::min<Eigen::Index>(static_cast<Eigen::Index>(t), cols - 2);
  const double fu = u - a, ft = t - b;
  return (1 - fu) * (1 - ft) * values_(a, b) + fu * (1 - ft) * values_(a + 1, b) +
         (1 - fu) * ft * values_(a, b + 1) + fu * ft * values_(a + 1, b + 1);
}

double DiscountedReturn(const std::vector<double>& rewards, double discount) {
  double total = 0.0, weight = 1.0;
  for (double r : rewards) {
    total += weight * r;
    weight *= discount;
  }
  return total;
}

PlannedAction PlanExhaustive(const RewardMap& reward, const UnicycleState& state,
                             const UnicycleOptions& options) {
  PlannedAction action;
  action.value =
      BestValue(reward, state, options, std::max(1, options.lookahead), &action.v, &action.w);
  return action;
}

bool Rollout(const RewardMap& reward, const Policy& policy, const Eigen::MatrixXd& starts,
             int horizon, const UnicycleOptions& options, double* mean_return,
             std::vector<std::vector<UnicycleState>>* paths, std::string* error) {
  const Eigen::Index n = starts.rows();
  const auto [v_lo, v_hi] =
      std::minmax_element(options.linear_velocities.begin(), options.linear_velocities.end());
  const auto [w_lo, w_hi] =
      std::minmax_element(options.angular_velocities.begin(), options.angular_velocities.end());
  Eigen::MatrixXd states = starts;
  Eigen::VectorXd returns = Eigen::VectorXd::Zero(n);
  if (paths) {
    paths->assign(n, {});
    for (Eigen::Index i = 0; i < n; ++i)
      (*paths)[i].push_back({states(i, 0), states(i, 1), states(i, 2)});
  }
  double weight = 1.0;
  for (int t = 0; t < horizon; ++t) {
    Eigen::MatrixXd actions;
    if (!policy(states, &actions, error)) return false;
    if (actions.rows() != n || actions.cols() != 2 || !actions.allFinite()) {
      *error = "policy returned a bad action matrix";
      return false;
    }
    for (Eigen::Index i = 0; i < n; ++i) {
      const double v = std::min(*v_hi, std::max(*v_lo, actions(i, 0)));
      const double w = std::min(*w_hi, std::max(*w_lo, actions(i, 1)));
      const UnicycleState next =
          StepUnicycle({states(i, 0), states(i, 1), states(i, 2)}, v, w, options.dt);
      states.row(i) << next.x, next.y, next.heading;
      returns[i] += weight * reward(next.x, next.y);
      if (paths) (*paths)[i].push_back(next);
    }
    weight *= options.discount;
  }
  *mean_return = n > 0 ? returns.mean() : 0.0;
  return true;
}

Policy ExpertPolicy(const RewardMap& reward, const UnicycleOptions& options) {
  return [&reward, options](const Eigen::MatrixXd& states, Eigen::MatrixXd* actions, std::string*) {
    actions->resize(states.rows(), 2);
    for (Eigen::Index i = 0; i < states.rows(); ++i) {
      const PlannedAction a =
          PlanExhaustive(reward, {states(i, 0), states(i, 1), states(i, 2)}, options);
      actions->row(i) << a.v, a.w;
    }
    return true;
  };
}

namespace {
constexpr internal::EnumName<DemonstrationFault> kDemonstrationFaultNames[] = {
    {DemonstrationFault::kOtherMap, "other-map"},
    {DemonstrationFault::kNovice, "novice"},
    {DemonstrationFault::kAdversary, "adversary"},
};
}  // namespace

const char* ToString(DemonstrationFault fault) {
  return internal::NameOf(kDemonstrationFaultNames, fault);
}

bool DemonstrationFaultFromString(const std::string& text, DemonstrationFault* fault) {
  return internal::ValueOf(kDemonstrationFaultNames, text, fault);
}

NavigationProblem MakeNavigationProblem(const NavigationOptions& options) {
  // Separate streams, so that the outlier rate changes which trajectories are outliers and nothing
  // else.
  std::mt19937_64 seeds(options.seed);
  const std::uint64_t map_seed = seeds();
  std::vector<std::uint64_t> other_seeds(std::max(1, options.other_maps));
  for (auto& s : other_seeds) s = seeds();
  std::mt19937_64 starts(seeds()), choice(seeds()), evaluation(seeds());
  std::mt19937_64 novice_noise(seeds());  // drawn last: the other streams stay as they were

  NavigationProblem p;
  p.reward = RewardMap(RandomField(2, 1.0, options.length_scale, options.features, map_seed),
                       options.map_resolution);
  const int T = options.trajectories, S = options.steps;
  std::vector<int> order(T);
  std::iota(order.begin(), order.end(), 0);
  std::shuffle(order.begin(), order.end(), choice);
  const int outliers = static_cast<int>(std::lround(options.outlier_rate * T));
  std::vector<int> outlier_slot(T, -1);
  for (int k = 0; k < outliers && k < T; ++k) outlier_slot[order[k]] = k;
  std::vector<std::unique_ptr<RewardMap>> others(other_seeds.size());
  const RewardMap negated(-p.reward.values());
  UnicycleOptions novice = options.unicycle;
  novice.lookahead = 1;
  const auto& turns = options.unicycle.angular_velocities;
  const double min_turn = *std::min_element(turns.begin(), turns.end());
  const double max_turn = *std::max_element(turns.begin(), turns.end());
  std::normal_distribution<double> turn_noise(0.0, kPi / 4.0);
  const std::vector<DemonstrationFault> kinds =
      options.outlier_kinds.empty() ? std::vector<DemonstrationFault>{DemonstrationFault::kOtherMap}
                                    : options.outlier_kinds;

  p.states.resize(T * S, 3);
  p.actions.resize(T * S, 2);
  p.trajectory.resize(T * S);
  p.is_outlier.assign(T * S, false);
  for (int t = 0; t < T; ++t) {
    UnicycleState state = RandomStart(&starts);
    const RewardMap* map = &p.reward;
    const bool outlier = outlier_slot[t] >= 0;
    const DemonstrationFault kind =
        outlier ? kinds[outlier_slot[t] % kinds.size()] : DemonstrationFault::kOtherMap;
    const bool is_novice = outlier && kind == DemonstrationFault::kNovice;
    if (outlier && kind == DemonstrationFault::kAdversary) map = &negated;
    if (outlier && kind == DemonstrationFault::kOtherMap) {
      // Outlier k of this kind uses map k / |kinds| mod other_maps, as before with one kind.
      const size_t which = (outlier_slot[t] / kinds.size()) % others.size();
      if (!others[which])
        others[which] = std::make_unique<RewardMap>(
            RandomField(2, 1.0, options.length_scale, options.features, other_seeds[which]),
            options.map_resolution);
      map = others[which].get();
    }
    for (int s = 0; s < S; ++s) {
      const int row = t * S + s;
      PlannedAction a = PlanExhaustive(*map, state, is_novice ? novice : options.unicycle);
      if (is_novice) a.w = std::clamp(a.w + turn_noise(novice_noise), min_turn, max_turn);
      p.states.row(row) << state.x, state.y, state.heading;
      p.actions.row(row) << a.v, a.w;
      p.trajectory[row] = t;
      p.is_outlier[row] = outlier;
      state = StepUnicycle(state, a.v, a.w, options.unicycle.dt);
    }
  }
  p.starts.resize(options.evaluation_starts, 3);
  for (int i = 0; i < options.evaluation_starts; ++i) {
    const UnicycleState s = RandomStart(&evaluation);
    p.starts.row(i) << s.x, s.y, s.heading;
  }
  return p;
}

Eigen::MatrixXd PolicyFeatures(const Eigen::MatrixXd& states) {
  Eigen::MatrixXd features(states.rows(), 4);
  features.col(0) = states.col(0);
  features.col(1) = states.col(1);
  features.col(2) = states.col(2).array().cos().matrix();
  features.col(3) = states.col(2).array().sin().matrix();
  return features;
}

bool NavigationExperimentOptions::IsValid(std::string* error) const {
  if (!internal::CheckRunsAndRates(runs, outlier_rates, error)) return false;
  if (threads < 0) {
    *error = "threads must be non-negative";
    return false;
  }
  if (problem.trajectories < 2 || problem.steps < 1 || problem.evaluation_starts < 1 ||
      problem.horizon < 1 || problem.map_resolution < 2 || problem.unicycle.lookahead < 1 ||
      problem.unicycle.linear_velocities.empty() || problem.unicycle.angular_velocities.empty()) {
    *error = "navigation problem options out of range";
    return false;
  }
  if (!full_scale.IsValid(error)) return false;
  const std::vector<std::string> known = LearnerNames();
  for (const std::string& method : methods) {
    if (std::find(known.begin(), known.end(), method) == known.end()) {
      *error = "unknown method '" + method + "'";
      return false;
    }
  }
  return true;
}

namespace {

struct NavigationRunOutput {
  std::vector<NavigationRunRecord> records;
  double expert_reward = 0.0;
  bool display = false;
  NavigationProblem problem;
  std::vector<std::vector<std::vector<UnicycleState>>> paths;  // per method (last: expert)
};

// A learned policy: features -> standardised actions -> actions.
struct LearnedPolicy {
  const Learner* learner;
  Eigen::RowVector2d offset, scale;
  bool operator()(const Eigen::MatrixXd& states, Eigen::MatrixXd* actions,
                  std::string* error) const {
    Eigen::MatrixXd mean;
    if (!learner->Predict(PolicyFeatures(states), &mean, error)) return false;
    *actions = (mean.array().rowwise() * scale.array()).rowwise() + offset.array();
    return true;
  }
};

void FitOne(const std::string& method, const NavigationProblem& problem,
            const NavigationExperimentOptions& options, const LearnerOptions& learner_options,
            NavigationRunRecord* record, std::vector<std::vector<UnicycleState>>* paths) {
  const auto start = std::chrono::steady_clock::now();
  const int n = static_cast<int>(problem.states.rows());
  const bool reference = method == "LfD-Ref";
  std::vector<int> keep;
  for (int i = 0; i < n; ++i)
    if (!reference || !problem.is_outlier[i]) keep.push_back(i);
  Eigen::MatrixXd states(keep.size(), 3), actions(keep.size(), 2);
  std::vector<int> groups(keep.size());
  for (size_t k = 0; k < keep.size(); ++k) {
    states.row(k) = problem.states.row(keep[k]);
    actions.row(k) = problem.actions.row(keep[k]);
    groups[k] = problem.trajectory[keep[k]];
  }
  // Standardise each action column (v and w differ by an order of magnitude and share one kernel).
  LearnedPolicy policy;
  policy.offset = actions.colwise().mean();
  policy.scale =
      ((actions.rowwise() - policy.offset).array().square().colwise().mean()).sqrt().matrix();
  for (int c = 0; c < 2; ++c)
    if (!(policy.scale[c] > 0.0)) policy.scale[c] = 1.0;
  const Eigen::MatrixXd targets =
      (actions.rowwise() - policy.offset).array().rowwise() / policy.scale.array();
  std::string error;
  std::unique_ptr<Learner> learner = MakeLearner(method, learner_options, &error);
  double mean_return = 0.0;
  if (!learner || !learner->Fit(PolicyFeatures(states), targets, groups, &error)) {
    record->error = error.empty() ? "fit failed without a message" : error;
    record->seconds = internal::SecondsSince(start);
    return;
  }
  policy.learner = learner.get();
  const Policy as_function = [&policy](const Eigen::MatrixXd& s, Eigen::MatrixXd* a,
                                       std::string* e) { return policy(s, a, e); };
  if (!Rollout(problem.reward, as_function, problem.starts, options.problem.horizon,
               options.problem.unicycle, &mean_return, paths, &error)) {
    record->error = error;
    record->seconds = internal::SecondsSince(start);
    return;
  }
  record->seconds = internal::SecondsSince(start);
  Eigen::VectorXd leverage;
  if (reference) {
    leverage = Eigen::VectorXd::Ones(n);
    for (int i = 0; i < n; ++i)
      if (problem.is_outlier[i]) leverage[i] = 0.0;
  } else {
    leverage = learner->leverage();
  }
  if (leverage.size() != n) {
    record->error = "leverage has wrong size";
    return;
  }
  record->success = true;
  record->expected_reward = mean_return;
  record->sparsity = Sparsity(leverage);
  DetectionScores(leverage, problem.is_outlier, kFlagBelow, &record->recall, &record->precision);
  const int trajectories =
      1 + *std::max_element(problem.trajectory.begin(), problem.trajectory.end());
  Eigen::VectorXd mean_leverage = Eigen::VectorXd::Zero(trajectories);
  Eigen::VectorXd samples = Eigen::VectorXd::Zero(trajectories);
  std::vector<bool> bad_trajectory(trajectories, false);
  for (int i = 0; i < n; ++i) {
    mean_leverage[problem.trajectory[i]] += leverage[i];
    samples[problem.trajectory[i]] += 1.0;
    if (problem.is_outlier[i]) bad_trajectory[problem.trajectory[i]] = true;
  }
  mean_leverage = mean_leverage.cwiseQuotient(samples.cwiseMax(1.0));
  DetectionScores(mean_leverage, bad_trajectory, kFlagBelow, &record->trajectory_recall,
                  &record->trajectory_precision);
}

void WriteTrajectories(const std::string& label,
                       const std::vector<std::vector<UnicycleState>>& paths, int limit,
                       std::string* text) {
  for (int p = 0; p < static_cast<int>(paths.size()) && p < limit; ++p) {
    for (size_t s = 0; s < paths[p].size(); ++s) {
      *text += internal::CsvLine()
                   .Add(label)
                   .Add(p)
                   .Add(static_cast<int>(s))
                   .Add(paths[p][s].x)
                   .Add(paths[p][s].y)
                   .Add(paths[p][s].heading)
                   .Add(0)
                   .Text();
    }
  }
}

bool WriteOutputs(const NavigationExperimentOptions& options,
                  const NavigationExperimentResult& result,
                  const std::vector<NavigationRunOutput>& outputs, std::string* error) {
  const std::string& dir = options.out_dir;
  std::string runs =
      "rate_index,outlier_rate,run,method,success,expected_reward,expert_reward,sparsity,recall,"
      "precision,seconds,trajectory_recall,trajectory_precision\n";
  for (const NavigationRunRecord& r : result.records) {
    runs += internal::CsvLine()
                .Add(r.rate_index)
                .Add(r.outlier_rate)
                .Add(r.run)
                .Add(r.method)
                .Add(r.success ? 1 : 0)
                .Add(r.expected_reward)
                .Add(r.expert_reward)
                .Add(r.sparsity)
                .Add(r.recall)
                .Add(r.precision)
                .Add(r.seconds)
                .Add(r.trajectory_recall)
                .Add(r.trajectory_precision)
                .Text();
  }
  if (!WriteFileAtomically(dir + "/runs.csv", runs, error)) return false;
  std::string summary = "method,outlier_rate,runs,failures";
  for (const char* metric : kMetricNames)
    summary += std::string(",") + metric + "_mean," + metric + "_se";
  summary += "\n";
  for (const SummaryRow& row : result.summary) {
    internal::CsvLine line;
    line.Add(row.method).Add(row.outlier_rate).Add(row.runs).Add(row.failures);
    for (int m = 0; m < kMetrics; ++m) line.Add(row.mean[m]).Add(row.standard_error[m]);
    summary += line.Text();
  }
  if (!WriteFileAtomically(dir + "/summary.csv", summary, error)) return false;
  for (const NavigationRunOutput& out : outputs) {
    if (!out.display) continue;
    const Eigen::MatrixXd& values = out.problem.reward.values();
    std::string map = "x1,x2,reward\n";
    for (Eigen::Index a = 0; a < values.rows(); ++a)
      for (Eigen::Index b = 0; b < values.cols(); ++b)
        map += internal::CsvLine()
                   .Add(a / (values.rows() - 1.0))
                   .Add(b / (values.cols() - 1.0))
                   .Add(values(a, b))
                   .Text();
    if (!WriteFileAtomically(dir + "/navigation_map.csv", map, error)) return false;
    std::string text = "method,trajectory,step,x,y,heading,is_outlier\n";
    const NavigationProblem& p = out.problem;
    for (Eigen::Index i = 0; i < p.states.rows(); ++i) {
      const int step = static_cast<int>(i % options.problem.steps);
      text += internal::CsvLine()
                  .Add("demo")
                  .Add(p.trajectory[i])
                  .Add(step)
                  .Add(p.states(i, 0))
                  .Add(p.states(i, 1))
                  .Add(p.states(i, 2))
                  .Add(p.is_outlier[i] ? 1 : 0)
                  .Text();
    }
    for (size_t m = 0; m < result.methods.size(); ++m)
      WriteTrajectories(result.methods[m], out.paths[m], options.display_rollouts, &text);
    WriteTrajectories("Expert", out.paths.back(), options.display_rollouts, &text);
    if (!WriteFileAtomically(dir + "/navigation_trajectories.csv", text, error)) return false;
    std::string info = "outlier_rate,run\n" +
                       internal::CsvLine().Add(out.records.front().outlier_rate).Add(0).Text();
    if (!WriteFileAtomically(dir + "/navigation_display.csv", info, error)) return false;
  }
  std::string notes;
  for (const std::string& note : result.notes) notes += note + "\n";
  return WriteFileAtomically(dir + "/notes.txt", notes, error);
}

}  // namespace

bool RunNavigationExperiment(const NavigationExperimentOptions& options,
                             NavigationExperimentResult* result, std::string* error) {
  const auto start = std::chrono::steady_clock::now();
  *result = NavigationExperimentResult();
  if (!options.IsValid(error)) return false;
  result->methods = options.methods.empty() ? LearnerNames() : options.methods;
  const int rates = static_cast<int>(options.outlier_rates.size());
  int display_rate = 0;
  for (int r = 1; r < rates; ++r)
    if (std::abs(options.outlier_rates[r] - options.display_rate) <
        std::abs(options.outlier_rates[display_rate] - options.display_rate))
      display_rate = r;
  const int tasks = rates * options.runs;
  const int methods = static_cast<int>(result->methods.size());
  std::vector<NavigationRunOutput> outputs(tasks);
  internal::Progress progress("navigation", tasks, options.progress);
  LearnerOptions learner_options;
  learner_options.threads = 1;
  learner_options.should_stop = options.should_stop;
  learner_options.ard = options.ard;
  learner_options.full_scale = options.full_scale;
  learner_options.solver = options.solver;
  const auto task = [&](int t) {
    const int rate_index = t / options.runs, run = t % options.runs;
    const std::uint64_t seed = RunSeed(options.seed, rate_index, run);
    NavigationOptions problem_options = options.problem;
    problem_options.outlier_rate = options.outlier_rates[rate_index];
    problem_options.seed = seed;
    NavigationRunOutput& out = outputs[t];
    out.problem = MakeNavigationProblem(problem_options);
    out.display = run == 0 && rate_index == display_rate;
    std::vector<std::vector<UnicycleState>> expert_paths;
    std::string expert_error;
    Rollout(out.problem.reward, ExpertPolicy(out.problem.reward, options.problem.unicycle),
            out.problem.starts, options.problem.horizon, options.problem.unicycle,
            &out.expert_reward, out.display ? &expert_paths : nullptr, &expert_error);
    LearnerOptions run_options = learner_options;
    run_options.seed = seed;
    out.records.resize(methods);
    out.paths.resize(methods + 1);
    for (int m = 0; m < methods; ++m) {
      NavigationRunRecord& record = out.records[m];
      record.rate_index = rate_index;
      record.outlier_rate = problem_options.outlier_rate;
      record.run = run;
      record.method = result->methods[m];
      record.expert_reward = out.expert_reward;
      try {
        FitOne(record.method, out.problem, options, run_options, &record,
               out.display ? &out.paths[m] : nullptr);
      } catch (const std::exception& e) {
        record.success = false;
        record.error = std::string("exception: ") + e.what();
      }
    }
    out.paths[methods] = std::move(expert_paths);
    if (!out.display) out.problem = NavigationProblem();
    progress.Done();
  };
  if (!internal::ParallelFor(tasks, options.threads, task, error, options.should_stop))
    return false;

  for (const NavigationRunOutput& out : outputs)
    for (const NavigationRunRecord& record : out.records) result->records.push_back(record);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  for (int r = 0; r < rates; ++r) {
    for (int m = 0; m <= methods; ++m) {
      SummaryRow row;
      row.method = m < methods ? result->methods[m] : "Expert";
      row.outlier_rate = options.outlier_rates[r];
      std::vector<std::vector<double>> values(kMetrics);
      for (int run = 0; run < options.runs; ++run) {
        const NavigationRunOutput& out = outputs[r * options.runs + run];
        if (m == methods) {
          ++row.runs;
          values[0].push_back(out.expert_reward);
          continue;
        }
        const NavigationRunRecord& rec = out.records[m];
        if (!rec.success) {
          ++row.failures;
          continue;
        }
        ++row.runs;
        const double metric[kMetrics] = {
            rec.expected_reward,     rec.sparsity, rec.recall,
            rec.precision,           rec.seconds,  rec.trajectory_recall,
            rec.trajectory_precision};
        for (int k = 0; k < kMetrics; ++k) values[k].push_back(metric[k]);
      }
      row.mean.assign(kMetrics, nan);
      row.standard_error.assign(kMetrics, nan);
      for (int k = 0; k < kMetrics; ++k)
        if (!values[k].empty())
          MeanAndStandardError(values[k], &row.mean[k], &row.standard_error[k]);
      result->summary.push_back(row);
    }
  }
  std::set<std::string> reported;
  for (const NavigationRunRecord& record : result->records) {
    if (!record.success && reported.insert(record.method).second)
      result->notes.push_back(record.method + ": failed at rate " +
                              FormatDouble(record.outlier_rate) + " run " +
                              std::to_string(record.run) + ": " + record.error);
  }
  result->seconds = internal::SecondsSince(start);
  if (!options.out_dir.empty() && !WriteOutputs(options, *result, outputs, error)) return false;
  return true;
}

}  // namespace levgp
