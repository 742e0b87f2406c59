// levgp evaluate: the log marginal likelihood and both gradients at given leverages and
// hyperparameters.
#include <chrono>
#include <memory>

#include "commands.h"
#include "levgp/io/rank_data.h"
#include "levgp/likelihood/marginal_likelihood.h"
#include "levgp/likelihood/vecchia_likelihood.h"
#include "levgp/linalg/mpi_session.h"

namespace levgp {
namespace cli {

int RunEvaluate(const EvaluateArgs& args) {
  const auto start = std::chrono::steady_clock::now();
  std::string error;
  if (!CheckWritable(args.report, &error)) return Fail(kExitUsage, "--report: " + error);
  LoadedData data;
  if (!ParseDataFlags(args.data, &data)) return kExitUsage;
  GradientMethod method = GradientMethod::kExact;
  if (!FromString(args.gradient, &method)) {
    return Fail(kExitUsage, "--gradient: unknown method '" + args.gradient +
                                "' (expected exact or stochastic)");
  }
  // MUMPS with the stochastic gradient: each rank reads its part of the file, and no process
  // holds the data (the exact gradient's inverse entries come to rank 0 with B, so it reads here).
  bool on_ranks = data.solver == SolverType::kMumps && HasMumps() &&
                  method == GradientMethod::kStochastic &&
                  data.kernel_type == KernelType::kWendland;
  RankSamples samples;
  if (!LoadDataOnRanksOrHere(args.data, 0, &on_ranks, &data, &samples)) return kExitUsage;
  const int dims = on_ranks ? samples.dims : static_cast<int>(data.inputs.cols());

  Kernel kernel = Kernel::Of(data.kernel_type, 1.0, 1.0, 0.01, data.kernel_smoothness);
  if (args.data.ard) kernel.set_input_scales(std::vector<double>(dims, 1.0));
  if (!ApplyHyperSpec(args.data.hyper, /*require_all=*/true, &kernel, &error)) {
    return Fail(kExitUsage, error);
  }
  if (!kernel.IsValid(dims, &error)) return Fail(kExitUsage, "--hyper: " + error);

  LikelihoodOptions options;
  options.solver = data.solver;
  ApplySolverFlags(args.data, &options);
  options.probes = args.probes;
  options.seed = args.seed;
  options.gradient = method;
  if (!ParseMemoryLimit(args.data.max_memory, &options.max_memory_bytes, &error))
    return Fail(kExitUsage, error);
  if (!options.IsValid(&error)) return Fail(kExitUsage, "invalid options: " + error);
  if (!(on_ranks ? CheckMemory(samples, kernel, options, &error)
                 : CheckMemory(data.inputs, static_cast<int>(data.outputs.cols()), kernel, options,
                               &error)))
    return Fail(kExitFailure, error);

  // The nearest-neighbour likelihood is its own room; every other solver is MarginalLikelihood's.
  const bool vecchia = data.solver == SolverType::kVecchia && !on_ranks;
  std::unique_ptr<Likelihood> made;
  std::string solver_name = ToString(SolverType::kVecchia);
  if (vecchia) {
    made = std::make_unique<VecchiaLikelihood>(data.inputs, data.outputs, kernel, data.modulation,
                                               options.vecchia);
  } else {
    auto marginal =
        on_ranks ? std::make_unique<MarginalLikelihood>(samples, kernel, data.modulation, options)
                 : std::make_unique<MarginalLikelihood>(data.inputs, data.outputs, kernel,
                                                        data.modulation, options);
    solver_name = marginal->solver_name();
    made = std::move(marginal);
  }
  Likelihood& likelihood = *made;
  LikelihoodEvaluation evaluation;
  if (!likelihood.Evaluate(data.leverage, /*want_leverage_gradient=*/true,
                           /*want_hyper_gradient=*/likelihood.has_hyper_gradient(), &evaluation,
                           &error)) {
    return Fail(kExitFailure, "evaluation failed: " + error);
  }
  if (evaluation.jitter > 0.0) {
    Warn("K was not numerically positive definite: the factorisation added a diagonal jitter of " +
         FormatDouble(evaluation.jitter) + " (reported as \"jitter\")");
  }
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();

  const std::vector<std::string> names = kernel.HyperparameterNames();
  const bool stochastic = options.gradient == GradientMethod::kStochastic;
  JsonObject log_hyper;
  JsonObject log_hyper_stderr;
  for (size_t i = 0; i < names.size(); ++i) {
    const Eigen::Index k = static_cast<Eigen::Index>(i);
    if (k < evaluation.log_hyper_gradient.size()) {
      log_hyper.Add(names[i], evaluation.log_hyper_gradient[k]);
    }
    if (k < evaluation.log_hyper_gradient_stderr.size()) {
      log_hyper_stderr.Add(names[i], evaluation.log_hyper_gradient_stderr[k]);
    }
  }
  JsonObject gradient;
  gradient.Add("leverage", evaluation.leverage_gradient);
  gradient.Add("log_hyper", log_hyper);
  if (stochastic) {
    gradient.Add("leverage_stderr", evaluation.leverage_gradient_stderr);
    gradient.Add("log_hyper_stderr", log_hyper_stderr);
  }

  JsonObject report;
  report.Add("log_marginal_likelihood", evaluation.log_marginal_likelihood)
      .Add("gradient", gradient)
      .Add("n", likelihood.num_samples())
      .Add("outputs", static_cast<int>(on_ranks ? samples.outputs : data.outputs.cols()))
      .Add("solver", solver_name)
      .Add("data_on_ranks", on_ranks)
      .Add("gradient_method", ToString(options.gradient))
      .Add("kernel", kernel.Name())
      .Add("modulation", ToString(data.modulation))
      .Add("hyper", HyperObject(kernel))
      .Add("jitter", evaluation.jitter)
      .Add("seconds", seconds);
  if (stochastic) report.Add("probes", options.probes);
  if (!WriteFileAtomically(args.report, report.Dump() + "\n", &error)) {
    return Fail(kExitFailure, error);
  }
  return kExitSuccess;
}

}  // namespace cli
}  // namespace levgp
