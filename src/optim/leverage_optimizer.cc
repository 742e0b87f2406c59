#include "levgp/optim/leverage_optimizer.h"

#include <chrono>
#include <cmath>
#include <iomanip>
#include <sstream>

namespace levgp {

const char* ToString(LeverageOptimizer::Termination termination) {
  switch (termination) {
    case LeverageOptimizer::Termination::kFunctionTolerance:
      return "function_tolerance";
    case LeverageOptimizer::Termination::kGradientTolerance:
      return "gradient_tolerance";
    case LeverageOptimizer::Termination::kMaxIterations:
      return "max_iterations";
    case LeverageOptimizer::Termination::kNumericalFailure:
      return "numerical_failure";
    case LeverageOptimizer::Termination::kCancelled:
      return "cancelled";
    default:
      return "not_run";
  }
}

double SparsityLevel(const Eigen::VectorXd& leverage, double threshold) {
  if (leverage.size() == 0) return 0.0;
  return static_cast<double>((leverage.array() < 1.0 - threshold).count()) / leverage.size();
}

void ProximalStep(Regularizer regularizer, double lambda, double step, Eigen::VectorXd* u) {
  const double shrink = step * lambda;
  for (Eigen::Index i = 0; i < u->size(); ++i) {
    double& g = (*u)[i];
    switch (regularizer) {
      case Regularizer::kL1: {
        // Soft-threshold g - 1 by t lambda, i.e. move toward 1 by at most t lambda.
        const double offset = g - 1.0;
        g = 1.0 + (offset > shrink ? offset - shrink : offset < -shrink ? offset + shrink : 0.0);
        break;
      }
      case Regularizer::kL2:
        g = (g + shrink) / (1.0 + shrink);
        break;
      case Regularizer::kNone:
        break;
    }
    g = std::min(1.0, std::max(0.0, g));
  }
}

double RegularizerValue(Regularizer regularizer, double lambda, const Eigen::VectorXd& g) {
  switch (regularizer) {
    case Regularizer::kL1:
      return lambda * (g.array() - 1.0).abs().sum();
    case Regularizer::kL2:
      return 0.5 * lambda * (g.array() - 1.0).square().sum();
    default:
      return 0.0;
  }
}

bool LeverageOptimizer::Options::IsValid(std::string* error) const {
  auto fail = [error](const std::string& what) {
    if (error) *error = what;
    return false;
  };
  if (!(function_tolerance >= 0.0)) return fail("function_tolerance must be >= 0");
  if (!(gradient_tolerance >= 0.0)) return fail("gradient_tolerance must be >= 0");
  if (max_iterations < 0) return fail("max_iterations must be >= 0");
  if (stall_window < 1) return fail("stall_window must be >= 1");
  if (!(step_shrink > 0.0 && step_shrink < 1.0)) return fail("step_shrink must lie in (0, 1)");
  if (!(step_growth >= 1.0)) return fail("step_growth must be >= 1");
  if (max_backtracks < 1) return fail("max_backtracks must be >= 1");
  return true;
}

bool LeverageOptimizer::Summary::IsSolutionUsable() const {
  return termination == Termination::kFunctionTolerance ||
         termination == Termination::kGradientTolerance ||
         termination == Termination::kMaxIterations;
}

std::string LeverageOptimizer::Summary::BriefReport() const {
  std::ostringstream s;
  s << "PLM: " << ToString(termination) << ", " << iterations << " iterations, objective "
    << std::setprecision(10) << initial_objective << " -> " << final_objective << ", LML "
    << final_log_marginal_likelihood << ", sparsity " << std::setprecision(3) << sparsity << ", "
    << seconds << " s";
  return s.str();
}

std::string LeverageOptimizer::Summary::FullReport() const {
  std::ostringstream s;
  s << BriefReport() << "\n" << message << "\n";
  s << "iter        objective              LML        step    |proj grad|  sparsity   seconds\n";
  for (const IterationRecord& r : trace) {
    s << std::setw(4) << r.iteration << " " << std::setw(16) << std::setprecision(10) << r.objective
      << " " << std::setw(16) << r.log_marginal_likelihood << " " << std::setw(11)
      << std::setprecision(3) << r.step << " " << std::setw(12) << r.projected_gradient_norm << " "
      << std::setw(9) << r.sparsity << " " << std::setw(9) << r.seconds << "\n";
  }
  return s.str();
}

namespace {

// One call of LeverageOptimizer::Minimize past its checks: the state its steps share, and a method
// per step (Start, then Iterate for every iteration, then Finish). Start or Iterate returning
// false ends the run, with summary->termination and summary->message saying why.
class ProximalDescent {
 public:
  using Clock = std::chrono::steady_clock;
  using Options = LeverageOptimizer::Options;
  using Summary = LeverageOptimizer::Summary;
  using Termination = LeverageOptimizer::Termination;

  ProximalDescent(const Penalty& penalty, const Options& options, LeverageObjective* objective,
                  Summary* summary, Clock::time_point started, const Eigen::VectorXd& parameters)
      : options_(options),
        objective_(objective),
        summary_(summary),
        started_(started),
        reg_(penalty.regularizer),
        lambda_(penalty.lambda),
        g_(parameters.cwiseMax(0.0).cwiseMin(1.0)) {}

  // The objective and its gradient at the start, and the first trial step.
  bool Start();
  // One iteration: the point it steps from, the backtracking, then the accepted step.
  bool Iterate(int iteration);
  // The last iterate into *parameters, and the summary's final values.
  void Finish(Eigen::VectorXd* parameters);

 private:
  double Elapsed() const { return std::chrono::duration<double>(Clock::now() - started_).count(); }
  // The trial step from `base`; false when no step satisfied sufficient decrease.
  bool Backtrack(const Eigen::VectorXd& base, double f_base, const Eigen::VectorXd& gradient_base,
                 const Eigen::VectorXd& inertia, Eigen::VectorXd* trial, double* f_trial,
                 double* lml_trial, double* curvature);
  // The accepted trial becomes the iterate; false when a tolerance ends the run.
  bool Accept(int iteration, const Eigen::VectorXd& trial, double f_trial, double lml_trial,
              double F_trial, double projected_gradient_norm, double curvature);

  const Options& options_;
  LeverageObjective* const objective_;
  Summary* const summary_;
  const Clock::time_point started_;
  std::string error_;
  const Regularizer reg_;
  const double lambda_;
  Eigen::VectorXd g_;
  double f_ = 0.0, lml_ = 0.0;
  // The gradient at g is computed only when an iteration steps from g itself (plain or inertial
  // steps, and FISTA without extrapolation): FISTA otherwise steps from the extrapolated point,
  // where a gradient at g would cost one more selected inversion per iteration for nothing.
  Eigen::VectorXd gradient_;
  bool have_gradient_ = true;
  double F_ = 0.0;
  double step_ = 1.0;
  // Momentum state: the previous iterate (FISTA and inertial) and FISTA's t.
  Eigen::VectorXd previous_;
  double momentum_ = 1.0;
};

bool ProximalDescent::Start() {
  ++summary_->evaluations;
  ++summary_->gradient_evaluations;
  if (!objective_->Evaluate(g_, &f_, &gradient_, &lml_, &error_)) {
    summary_->termination = Termination::kNumericalFailure;
    summary_->message = "objective failed at the start: " + error_;
    return false;
  }
  F_ = f_ + RegularizerValue(reg_, lambda_, g_);
  summary_->initial_objective = F_;
  // First trial step: a unit move of the largest gradient entry, a scale-free guess.
  const double gmax = gradient_.lpNorm<Eigen::Infinity>();
  step_ = gmax > 0.0 ? 1.0 / gmax : 1.0;
  previous_ = g_;
  momentum_ = 1.0;
  summary_->termination = Termination::kMaxIterations;
  summary_->message = "reached max_iterations";
  return true;
}

bool ProximalDescent::Iterate(int iteration) {
  if (options_.should_stop && options_.should_stop()) {
    summary_->termination = Termination::kCancelled;
    summary_->message = "cancelled (should_stop) before iteration " + std::to_string(iteration);
    return false;
  }
  Eigen::VectorXd base;
  double f_base = f_;
  Eigen::VectorXd gradient_base;
  const double next_momentum = 0.5 * (1.0 + std::sqrt(1.0 + 4.0 * momentum_ * momentum_));
  const bool fista = options_.acceleration == Acceleration::kFista;
  const double extrapolation = fista ? (momentum_ - 1.0) / next_momentum : 0.0;
  if (fista) momentum_ = next_momentum;
  if (extrapolation > 0.0) {
    base = (g_ + extrapolation * (g_ - previous_)).cwiseMax(0.0).cwiseMin(1.0);
    ++summary_->evaluations;
    ++summary_->gradient_evaluations;
    double lml_base;
    if (!objective_->Evaluate(base, &f_base, &gradient_base, &lml_base, &error_)) {
      base.resize(0);  // Fall back to a plain step from g.
      momentum_ = 1.0;
    }
  }
  if (base.size() == 0) {
    if (!have_gradient_) {
      // Usually g was the last point factorised (the accepted trial), so this costs only the
      // gradient's trace terms.
      ++summary_->evaluations;
      ++summary_->gradient_evaluations;
      double lml_g;
      if (!objective_->Evaluate(g_, &f_, &gradient_, &lml_g, &error_)) {
        summary_->termination = Termination::kNumericalFailure;
        summary_->message = "gradient failed: " + error_;
        return false;
      }
      have_gradient_ = true;
    }
    base = g_;
    f_base = f_;
    gradient_base = gradient_;
  }
  // Backtracking on the sufficient-decrease condition of the proximal gradient step.
  Eigen::VectorXd trial;
  double f_trial = 0.0, lml_trial = 0.0;
  double curvature = 0.0;  // 2 (f(trial) - linear model) / |move|^2: f's curvature along the move.
  // Inertial (heavy-ball) term of iPiano: the gradient stays at g, so that the accepted trial's
  // factorisation serves the next gradient.
  const Eigen::VectorXd inertia = options_.acceleration == Acceleration::kInertial
                                      ? (options_.inertia * (g_ - previous_)).eval()
                                      : Eigen::VectorXd::Zero(g_.size()).eval();
  if (!Backtrack(base, f_base, gradient_base, inertia, &trial, &f_trial, &lml_trial, &curvature)) {
    summary_->termination = Termination::kNumericalFailure;
    summary_->message = "no step satisfied sufficient decrease" +
                        (error_.empty() ? std::string() : " (last error: " + error_ + ")");
    return false;
  }
  const double projected_gradient_norm = (trial - base).lpNorm<Eigen::Infinity>() / step_;
  const double F_trial = f_trial + RegularizerValue(reg_, lambda_, trial);
  if (F_trial > F_ && (extrapolation > 0.0 || inertia.any())) {
    // Adaptive restart (O'Donoghue & Candes): momentum made things worse; drop it and step from g.
    momentum_ = 1.0;
    previous_ = g_;
    return true;
  }
  return Accept(iteration, trial, f_trial, lml_trial, F_trial, projected_gradient_norm, curvature);
}

bool ProximalDescent::Backtrack(const Eigen::VectorXd& base, double f_base,
                                const Eigen::VectorXd& gradient_base,
                                const Eigen::VectorXd& inertia, Eigen::VectorXd* trial,
                                double* f_trial, double* lml_trial, double* curvature) {
  for (int b = 0; b < options_.max_backtracks; ++b) {
    *trial = base - step_ * gradient_base + inertia;
    ProximalStep(reg_, lambda_, step_, trial);
    const Eigen::VectorXd move = *trial - base;
    const double move_squared = move.squaredNorm();
    ++summary_->evaluations;
    if (objective_->Evaluate(*trial, f_trial, nullptr, lml_trial, &error_)) {
      const double excess = *f_trial - f_base - gradient_base.dot(move);
      if (excess <= move_squared / (2.0 * step_) + 1e-12 * std::abs(f_base)) {
        *curvature = move_squared > 0.0 ? 2.0 * excess / move_squared : 0.0;
        return true;
      }
    }
    ++summary_->backtracks;
    step_ *= options_.step_shrink;
  }
  return false;
}

bool ProximalDescent::Accept(int iteration, const Eigen::VectorXd& trial, double f_trial,
                             double lml_trial, double F_trial, double projected_gradient_norm,
                             double curvature) {
  previous_ = g_;
  g_ = trial;
  f_ = f_trial;
  lml_ = lml_trial;
  have_gradient_ = false;
  F_ = F_trial;
  summary_->iterations = iteration;
  LeverageOptimizer::IterationRecord record;
  record.iteration = iteration;
  record.objective = F_;
  record.log_marginal_likelihood = lml_;
  record.step = step_;
  record.projected_gradient_norm = projected_gradient_norm;
  record.sparsity = SparsityLevel(g_);
  record.seconds = Elapsed();
  summary_->trace.push_back(record);
  if (options_.progress) options_.progress(iteration, F_, lml_, record.sparsity, record.seconds);
  if (options_.on_iterate) options_.on_iterate(g_);
  if (projected_gradient_norm <= options_.gradient_tolerance) {
    summary_->termination = Termination::kGradientTolerance;
    summary_->message = "projected gradient norm below gradient_tolerance";
    return false;
  }
  // The gain over the last stall_window iterations, not the last one alone: with momentum a
  // single iteration can gain almost nothing in the middle of a descent.
  const int window = options_.stall_window;
  const int accepted_steps = static_cast<int>(summary_->trace.size());
  if (accepted_steps >= window) {
    const double F_before = accepted_steps == window
                                ? summary_->initial_objective
                                : summary_->trace[accepted_steps - 1 - window].objective;
    if (std::abs(F_before - F_) <= window * options_.function_tolerance * (1.0 + std::abs(F_))) {
      summary_->termination = Termination::kFunctionTolerance;
      summary_->message = "relative objective change below function_tolerance";
      return false;
    }
  }
  // Next trial step: step_growth times larger, but not past what the curvature just measured
  // allows (1/curvature would have passed the test here), so that a growth that is bound to fail
  // does not cost a factorisation.
  step_ *= options_.step_growth;
  if (options_.curvature_step && curvature > 0.0) step_ = std::min(step_, 1.0 / curvature);
  return true;
}

void ProximalDescent::Finish(Eigen::VectorXd* parameters) {
  *parameters = g_;
  summary_->final_objective = F_;
  summary_->final_log_marginal_likelihood = lml_;
  summary_->sparsity = SparsityLevel(g_);
  summary_->seconds = Elapsed();
}

}  // namespace

LeverageOptimizer::LeverageOptimizer() : penalty_(Penalty()), options_(Options()) {}
LeverageOptimizer::LeverageOptimizer(const Penalty& penalty)
    : penalty_(penalty), options_(Options()) {}

void LeverageOptimizer::Minimize(LeverageObjective* objective, Eigen::VectorXd* parameters,
                                 Summary* summary) const {
  const auto started = std::chrono::steady_clock::now();
  *summary = Summary();
  std::string error;
  if (!penalty_.IsValid(&error) || !options_.IsValid(&error)) {
    summary->termination = Termination::kNumericalFailure;
    summary->message = "invalid options: " + error;
    return;
  }
  ProximalDescent descent(penalty_, options_, objective, summary, started, *parameters);
  if (!descent.Start()) return;
  for (int iteration = 1; iteration <= options_.max_iterations; ++iteration)
    if (!descent.Iterate(iteration)) break;
  descent.Finish(parameters);
}

LikelihoodObjective::LikelihoodObjective(Likelihood* likelihood, std::vector<int> groups)
    : likelihood_(likelihood), groups_(std::move(groups)) {
  for (int id : groups_) num_groups_ = std::max(num_groups_, id + 1);
}

int LikelihoodObjective::NumParameters() const {
  return groups_.empty() ? likelihood_->num_samples() : num_groups_;
}

Eigen::VectorXd LikelihoodObjective::Expand(const Eigen::VectorXd& parameters) const {
  if (groups_.empty()) return parameters;
  Eigen::VectorXd leverage(groups_.size());
  for (size_t i = 0; i < groups_.size(); ++i) leverage[i] = parameters[groups_[i]];
  return leverage;
}

Eigen::VectorXd LikelihoodObjective::GroupMeans(const Eigen::VectorXd& leverage) const {
  if (groups_.empty()) return leverage;
  Eigen::VectorXd sum = Eigen::VectorXd::Zero(num_groups_);
  Eigen::VectorXd count = Eigen::VectorXd::Zero(num_groups_);
  for (size_t i = 0; i < groups_.size(); ++i) {
    sum[groups_[i]] += leverage[i];
    count[groups_[i]] += 1.0;
  }
  return sum.cwiseQuotient(count.cwiseMax(1.0));
}

bool LikelihoodObjective::Evaluate(const Eigen::VectorXd& parameters, double* value,
                                   Eigen::VectorXd* gradient, double* log_marginal_likelihood,
                                   std::string* error) {
  LikelihoodEvaluation evaluation;
  if (!likelihood_->Evaluate(Expand(parameters), gradient != nullptr, false, &evaluation, error))
    return false;
  *value = -evaluation.log_marginal_likelihood;
  if (log_marginal_likelihood) *log_marginal_likelihood = evaluation.log_marginal_likelihood;
  if (gradient) {
    if (groups_.empty()) {
      *gradient = -evaluation.leverage_gradient;
    } else {
      *gradient = Eigen::VectorXd::Zero(num_groups_);
      for (size_t i = 0; i < groups_.size(); ++i)
        (*gradient)[groups_[i]] -= evaluation.leverage_gradient[i];
    }
  }
  return true;
}

}  // namespace levgp
