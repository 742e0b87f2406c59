#include "levgp/optim/hyperparameter_fit.h"

#include <ceres/gradient_problem.h>
#include <ceres/gradient_problem_solver.h>
#include <ceres/iteration_callback.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <sstream>

#include "kernels/parallel.h"
#include "kernels/sampled_pairs.h"
#include "levgp/linalg/rank_samples.h"

namespace levgp {
namespace {

double Sigmoid(double u) { return 1.0 / (1.0 + std::exp(-u)); }

// The norm of the inputs' extent (largest minus smallest value per input), or 1 when it is not a
// positive number.
double Diameter(const Eigen::RowVectorXd& extent) {
  const double diameter = extent.norm();
  return diameter > 0.0 && std::isfinite(diameter) ? diameter : 1.0;
}

double InputDiameter(const Eigen::MatrixXd& inputs) {
  if (inputs.rows() == 0) return 1.0;
  return Diameter(inputs.colwise().maxCoeff() - inputs.colwise().minCoeff());
}

double InputDiameter(const RankSamples& samples) {
  if (samples.n == 0) return 1.0;
  Eigen::RowVectorXd lower, upper;
  InputBounds(samples, &lower, &upper);
  return Diameter(upper - lower);
}

// -L over the free log hyperparameters u (sigmoid-reparametrised into their box), for Ceres.
// Nothing may be thrown through Ceres: failures become `return false`, which Ceres treats as an
// infeasible point and backs off from.
class NegativeLogMarginal : public ceres::FirstOrderFunction {
 public:
  NegativeLogMarginal(Likelihood* likelihood, const Eigen::VectorXd& leverage,
                      const Eigen::VectorXd& start, const std::vector<int>& free,
                      const Eigen::VectorXd& lower, const Eigen::VectorXd& upper,
                      std::function<bool()> stop_requested, bool* stopped)
      : likelihood_(likelihood),
        stop_requested_(std::move(stop_requested)),
        stopped_(stopped),
        leverage_(leverage),
        start_(start),
        free_(free),
        lower_(lower),
        upper_(upper) {}

  int NumParameters() const override { return static_cast<int>(free_.size()); }
  int evaluations() const { return evaluations_; }

  Eigen::VectorXd LogHyper(const double* u) const {
    Eigen::VectorXd log_hyper = start_;
    for (size_t k = 0; k < free_.size(); ++k) {
      const int h = free_[k];
      log_hyper[h] = lower_[h] + (upper_[h] - lower_[h]) * Sigmoid(u[k]);
    }
    return log_hyper;
  }

  bool Evaluate(const double* u, double* cost, double* gradient) const override {
    // The iteration callback comes only after a whole line search (several factorisations and
    // gradients, half a minute on 5,000 dense samples): poll before each evaluation too. An
    // infeasible answer makes Ceres shrink the step, so the remaining tries cost nothing and the
    // line search ends.
    if (*stopped_ || stop_requested_()) {
      *stopped_ = true;
      return false;
    }
    ++evaluations_;
    try {
      Kernel kernel = likelihood_->kernel();
      kernel.SetLogHyperparameters(LogHyper(u));
      if (!likelihood_->SetKernel(kernel)) return false;
      LikelihoodEvaluation evaluation;
      std::string error;
      if (!likelihood_->Evaluate(leverage_, false, gradient != nullptr, &evaluation, &error))
        return false;
      *cost = -evaluation.log_marginal_likelihood;
      if (gradient) {
        for (size_t k = 0; k < free_.size(); ++k) {
          const int h = free_[k];
          const double s = Sigmoid(u[k]);
          gradient[k] = -evaluation.log_hyper_gradient[h] * (upper_[h] - lower_[h]) * s * (1.0 - s);
        }
      }
      return std::isfinite(*cost);
    } catch (...) {
      return false;
    }
  }

 private:
  Likelihood* likelihood_;
  std::function<bool()> stop_requested_;
  bool* stopped_;
  mutable int evaluations_ = 0;
  Eigen::VectorXd leverage_;
  Eigen::VectorXd start_;
  std::vector<int> free_;
  Eigen::VectorXd lower_;
  Eigen::VectorXd upper_;
};

// Ceres calls this after every iteration; it must not throw (a throwing should_stop is treated as a
// request to stop).
class StopCallback : public ceres::IterationCallback {
 public:
  StopCallback(const std::function<bool()>* should_stop, bool* stopped)
      : should_stop_(should_stop), stopped_(stopped) {}
  ceres::CallbackReturnType operator()(const ceres::IterationSummary&) override {
    if (*stopped_ || internal::AsksToStop(*should_stop_)) {
      *stopped_ = true;
      return ceres::SOLVER_TERMINATE_SUCCESSFULLY;
    }
    return ceres::SOLVER_CONTINUE;
  }

 private:
  const std::function<bool()>* should_stop_;
  bool* stopped_;
};

}  // namespace

bool HyperparameterFit::Options::IsValid(int num_hyperparameters, std::string* error) const {
  auto fail = [error](const std::string& what) {
    if (error) *error = what;
    return false;
  };
  if (lower_log_bounds.size() != upper_log_bounds.size())
    return fail("lower and upper log bounds must have the same size");
  if (lower_log_bounds.size() != 0 && lower_log_bounds.size() != num_hyperparameters)
    return fail("log bounds need one entry per hyperparameter");
  for (Eigen::Index i = 0; i < lower_log_bounds.size(); ++i) {
    if (!(lower_log_bounds[i] < upper_log_bounds[i]))
      return fail("log bound " + std::to_string(i) + " is empty (lower >= upper)");
  }
  if (max_iterations < 0) return fail("max_iterations must be >= 0");
  return true;
}

std::string HyperparameterFit::Summary::BriefReport() const {
  std::ostringstream s;
  s << "Hyperparameters: " << (converged ? "converged" : "not converged") << ", " << iterations
    << " iterations, " << evaluations << " evaluations, LML " << initial_log_marginal_likelihood
    << " -> " << final_log_marginal_likelihood << ", " << seconds << " s (" << message << ")";
  return s.str();
}

void DefaultLogBounds(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
                      const Kernel& kernel, Eigen::VectorXd* lower, Eigen::VectorXd* upper) {
  const double variance = OutputVariance(outputs);
  const double diameter = InputDiameter(inputs);
  const std::vector<std::string> names = kernel.HyperparameterNames();
  lower->resize(names.size());
  upper->resize(names.size());
  for (size_t h = 0; h < names.size(); ++h) {
    double lo, hi;
    if (names[h] == "g2") {
      lo = 1e-4 * variance;
      hi = 1e2 * variance;
    } else if (names[h] == "l2") {
      lo = std::pow(1e-3 * diameter, 2);
      hi = std::pow(10.0 * diameter, 2);
    } else if (names[h] == "radius") {
      lo = 1e-3 * diameter;
      hi = 10.0 * diameter;
    } else if (names[h] == "w2") {
      lo = 1e-8 * variance;
      hi = 10.0 * variance;
    } else {
      lo = 1e-3;
      hi = 1e3;
    }
    (*lower)[h] = std::log(lo);
    (*upper)[h] = std::log(hi);
  }
}

namespace {

// InitialKernel from the outputs' variance, the inputs' diameter and, for Wendland, the radius
// for 30 neighbours (computed only then).
Kernel InitialKernelFrom(KernelType type, double variance, double diameter, int smoothness,
                         const std::function<double(const Kernel&)>& radius_for_30) {
  if (type == KernelType::kSquaredExponential)
    return Kernel::SquaredExponential(variance, std::pow(0.1 * diameter, 2), 0.1 * variance);
  if (type == KernelType::kMatern)
    return Kernel::Matern(variance, std::pow(0.1 * diameter, 2), 0.1 * variance, smoothness);
  Kernel kernel = Kernel::Wendland(variance, diameter, 0.1 * variance);
  const double radius = radius_for_30(kernel);
  if (radius > 0.0 && std::isfinite(radius)) kernel.set_support_radius(radius);
  return kernel;
}

}  // namespace

Kernel InitialKernel(KernelType type, const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
                     int smoothness) {
  return InitialKernelFrom(
      type, OutputVariance(outputs), InputDiameter(inputs), smoothness,
      [&inputs](const Kernel& k) { return RadiusForNeighbours(inputs, k, 30.0); });
}

Kernel InitialKernel(KernelType type, const RankSamples& samples, int smoothness) {
  return InitialKernelFrom(type, OutputVariance(samples, Eigen::RowVectorXd::Zero(samples.outputs)),
                           InputDiameter(samples), smoothness, [&samples](const Kernel& k) {
                             return RadiusForNeighbours(samples, k, 30.0);
                           });
}

namespace {

// RadiusForNeighbours from the sampled samples alone (`sampled`: the rows ForEachSampledPair
// draws its pairs from, in order) and n; `diameter` gives the inputs' diameter when needed.
double RadiusFromSampledRows(const Eigen::MatrixXd& sampled, long long n, const Kernel& kernel,
                             double neighbours, const std::function<double()>& diameter) {
  const int d = static_cast<int>(sampled.cols());
  if (n < 2) return diameter();
  const std::vector<double>& scales = kernel.input_scales();
  std::vector<double> distances;
  const Eigen::Index count = sampled.rows();
  for (Eigen::Index a = 0; a < count; ++a) {
    for (Eigen::Index b = 0; b < count; ++b) {
      if (a == b) continue;
      double squared = 0.0;
      for (int k = 0; k < d; ++k) {
        const double scale = scales.empty() ? 1.0 : scales[k];
        const double delta = (sampled(a, k) - sampled(b, k)) / scale;
        squared += delta * delta;
      }
      distances.push_back(std::sqrt(squared));
    }
  }
  // The support is the open ball (k = 0 at the radius), so the quantile's next distance up.
  const double share = neighbours / (n - 1.0);
  if (share >= 1.0) return *std::max_element(distances.begin(), distances.end()) * (1.0 + 1e-9);
  const size_t index = std::min(distances.size() - 1,
                                static_cast<size_t>(share * static_cast<double>(distances.size())));
  std::nth_element(distances.begin(), distances.begin() + index, distances.end());
  const double radius = distances[index];
  return radius > 0.0 ? radius : diameter() * 1e-3;
}

std::vector<long long> SampledPairRows(long long n) {
  std::vector<long long> rows;
  for (long long a = 0; a < n; a += internal::SampledPairStride(n)) rows.push_back(a);
  return rows;
}

}  // namespace

double RadiusForNeighbours(const Eigen::MatrixXd& inputs, const Kernel& kernel, double neighbours) {
  const std::vector<long long> rows = SampledPairRows(inputs.rows());
  Eigen::MatrixXd sampled(static_cast<Eigen::Index>(rows.size()), inputs.cols());
  for (size_t r = 0; r < rows.size(); ++r)
    sampled.row(static_cast<Eigen::Index>(r)) = inputs.row(static_cast<Eigen::Index>(rows[r]));
  return RadiusFromSampledRows(sampled, inputs.rows(), kernel, neighbours,
                               [&inputs] { return InputDiameter(inputs); });
}

double RadiusForNeighbours(const RankSamples& samples, const Kernel& kernel, double neighbours) {
  Eigen::MatrixXd sampled, outputs;
  GatherRankRows(samples, SampledPairRows(samples.n), &sampled, &outputs);
  return RadiusFromSampledRows(sampled, samples.n, kernel, neighbours,
                               [&samples] { return InputDiameter(samples); });
}

HyperparameterFit::HyperparameterFit() : options_(Options()) {}

bool HyperparameterFit::Fit(Likelihood* likelihood, const Eigen::VectorXd& leverage, Kernel* kernel,
                            Summary* summary) const {
  const auto started = std::chrono::steady_clock::now();
  *summary = Summary();
  const Kernel initial = likelihood->kernel();
  const int num_hyper = initial.NumHyperparameters();
  std::string error;
  if (!options_.IsValid(num_hyper, &error)) {
    summary->message = "invalid options: " + error;
    return false;
  }
  if (!likelihood->has_hyper_gradient()) {
    // Ceres would fail at the first gradient and the start kernel come back as if fitted.
    summary->message =
        "the full-scale model has no hyperparameter gradient: fit the exact GP on a subsample "
        "(HyperparameterOptions::subsample)";
    return false;
  }
  const std::vector<std::string> names = initial.HyperparameterNames();
  for (const std::string& name : options_.fixed) {
    if (std::find(names.begin(), names.end(), name) == names.end()) {
      summary->message = "cannot hold '" + name + "' fixed: this kernel has no such hyperparameter";
      return false;
    }
  }
  Eigen::VectorXd lower = options_.lower_log_bounds, upper = options_.upper_log_bounds;
  if (lower.size() == 0) {
    DefaultLogBounds(likelihood->inputs(), likelihood->outputs(), initial, &lower, &upper);
  }
  const Eigen::VectorXd start = initial.LogHyperparameters();
  const auto radius = std::find(names.begin(), names.end(), "radius");
  const auto* marginal = dynamic_cast<const MarginalLikelihood*>(likelihood);
  const bool neighbour_cap =
      marginal && marginal->is_sparse() && options_.max_mean_neighbours > 0.0;
  if (options_.lower_log_bounds.size() == 0 && radius != names.end() &&
      (options_.max_support_radius > 0.0 || neighbour_cap)) {
    const int h = static_cast<int>(radius - names.begin());
    const double cap = std::log(
        options_.max_support_radius > 0.0
            ? options_.max_support_radius
            : RadiusForNeighbours(likelihood->inputs(), initial, options_.max_mean_neighbours));
    // Never below the start (a wider given radius may only shrink; the start at the bound is
    // clamped just inside it below) nor the lower bound.
    upper[h] = std::max({std::min(upper[h], cap), start[h], lower[h] + 1e-3});
  }
  std::vector<int> free;
  std::vector<double> u;
  for (int h = 0; h < num_hyper; ++h) {
    if (std::find(options_.fixed.begin(), options_.fixed.end(), names[h]) != options_.fixed.end())
      continue;
    free.push_back(h);
    // Start inside the box: clamp, then invert the sigmoid.
    const double span = upper[h] - lower[h];
    const double s = std::min(1.0 - 1e-6, std::max(1e-6, (start[h] - lower[h]) / span));
    u.push_back(std::log(s / (1.0 - s)));
  }
  // Cancellation through this fit's should_stop or the likelihood's own (LeveragedGP sets both).
  auto stop_requested = [this, likelihood] {
    return likelihood->StopRequested() || internal::AsksToStop(options_.should_stop);
  };
  auto cancel = [&] {
    *kernel = initial;
    summary->cancelled = true;
    summary->message = kCancelledMessage;
    return true;
  };
  LikelihoodEvaluation evaluation;
  if (stop_requested()) return cancel();
  if (!likelihood->Evaluate(leverage, false, false, &evaluation, &error)) {
    if (stop_requested()) return cancel();
    summary->message = "likelihood failed at the start: " + error;
    return false;
  }
  summary->initial_log_marginal_likelihood = evaluation.log_marginal_likelihood;
  summary->final_log_marginal_likelihood = evaluation.log_marginal_likelihood;
  *kernel = initial;
  if (free.empty()) {
    summary->converged = true;
    summary->message = "every hyperparameter is fixed";
    return true;
  }
  bool stopped = false;
  auto* function = new NegativeLogMarginal(likelihood, leverage, start, free, lower, upper,
                                           stop_requested, &stopped);
  ceres::GradientProblem problem(function);  // takes ownership
  ceres::GradientProblemSolver::Options solver_options;
  solver_options.line_search_direction_type = ceres::LBFGS;
  // The standard initial inverse-Hessian scaling s^T y / y^T y (Nocedal and Wright, Eq. 7.20):
  // with Ceres' default (identity) the line searches took 3.3 evaluations per iteration, 1.5 with
  // it (73 against 18 evaluations on 2,000 samples, the same optimum to 4 digits).
  solver_options.use_approximate_eigenvalue_bfgs_scaling = true;
  solver_options.max_num_iterations = options_.max_iterations;
  solver_options.function_tolerance = options_.function_tolerance;
  solver_options.gradient_tolerance = options_.gradient_tolerance;
  solver_options.logging_type = ceres::SILENT;
  solver_options.minimizer_progress_to_stdout = false;
  StopCallback stop_callback(&options_.should_stop, &stopped);
  if (options_.should_stop) solver_options.callbacks.push_back(&stop_callback);
  ceres::GradientProblemSolver::Summary ceres_summary;
  ceres::Solve(solver_options, problem, u.data(), &ceres_summary);
  Kernel best = initial;
  best.SetLogHyperparameters(function->LogHyper(u.data()));
  if (stopped || stop_requested()) {
    // No evaluation at the solution: it is a factorisation the caller would throw away. The
    // likelihood is left at the last kernel Ceres tried.
    summary->iterations = static_cast<int>(ceres_summary.iterations.size());
    summary->evaluations = function->evaluations();
    summary->seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
    return cancel();
  }
  likelihood->SetKernel(best);
  if (!likelihood->Evaluate(leverage, false, false, &evaluation, &error)) {
    likelihood->SetKernel(initial);
    summary->message = "likelihood failed at the solution: " + error;
    return false;
  }
  if (evaluation.log_marginal_likelihood < summary->initial_log_marginal_likelihood) {
    // Never return something worse than the start.
    best = initial;
    likelihood->SetKernel(initial);
    likelihood->Evaluate(leverage, false, false, &evaluation, &error);
  }
  *kernel = best;
  summary->iterations = static_cast<int>(ceres_summary.iterations.size());
  summary->evaluations = function->evaluations();
  summary->final_log_marginal_likelihood = evaluation.log_marginal_likelihood;
  summary->cancelled = stopped;
  summary->converged = !stopped && ceres_summary.termination_type == ceres::CONVERGENCE;
  summary->message = stopped ? kCancelledMessage : ceres_summary.message;
  summary->seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
  return true;
}

}  // namespace levgp
