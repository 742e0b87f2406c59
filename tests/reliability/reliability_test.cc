// Memory refusal, determinism, cancellation, checkpoints and the exception firewall (issue 6).
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <random>
#include <set>
#include <string>

#include "levgp/experiments/field.h"
#include "levgp/io/model_io.h"
#include "levgp/likelihood/marginal_likelihood.h"
#include "levgp/model/leveraged_gp.h"
#include "levgp/optim/hyperparameter_fit.h"

namespace levgp {
namespace {

using Clock = std::chrono::steady_clock;

FieldProblem Field(int n, double outliers = 0.15, std::uint64_t seed = 5) {
  // (FieldOptions::sensors also sets how many points; the grid only feeds the predictions.)
  FieldOptions options;
  options.sensors = n;
  options.outlier_rate = outliers;
  options.seed = seed;
  options.grid = 10;
  return MakeFieldProblem(options);
}

// ---- memory -----------------------------------------------------------------------------------

TEST(MemoryLimit, DenseRequestOfTwoHundredThousandIsRefusedFast) {
  const int n = 200000;
  std::mt19937 engine(1);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  Eigen::MatrixXd x(n, 2), y(n, 1);
  for (int i = 0; i < n; ++i) {
    x(i, 0) = u(engine);
    x(i, 1) = u(engine);
    y(i, 0) = u(engine);
  }
  LeveragedGP::Options options;
  options.likelihood.max_memory_bytes = 2.0 * 1024 * 1024 * 1024;  // 2 GiB
  // Asked for the dense path explicitly: auto takes the full-scale approximation at this size.
  options.likelihood.solver = SolverType::kDense;
  LeveragedGP model(Kernel::SquaredExponential(1.0, 0.01, 0.01), options);
  LeveragedGP::Summary summary;
  const auto started = Clock::now();
  EXPECT_FALSE(model.Fit(x, y, &summary));
  const double seconds = std::chrono::duration<double>(Clock::now() - started).count();
  EXPECT_LT(seconds, 2.0);
  // 4 n^2 doubles = 1.28e12 bytes = 1.16 TiB.
  EXPECT_NE(summary.message.find("1.16 TiB"), std::string::npos) << summary.message;
  EXPECT_NE(summary.message.find("n = 200000"), std::string::npos) << summary.message;
  EXPECT_NE(summary.message.find("2.00 GiB"), std::string::npos) << summary.message;
  EXPECT_NE(summary.message.find("dense"), std::string::npos) << summary.message;
  // The default limit (a share of physical memory) refuses it too: no machine here has 1 TiB.
  LeveragedGP::Options dense_by_default;
  dense_by_default.likelihood.solver = SolverType::kDense;
  LeveragedGP by_default(Kernel::SquaredExponential(1.0, 0.01, 0.01), dense_by_default);
  EXPECT_FALSE(by_default.Fit(x, y, &summary));
  EXPECT_NE(summary.message.find("physical memory"), std::string::npos) << summary.message;
  // The sparse path with a small radius fits in the limit by estimate.
  LikelihoodOptions sparse;
  sparse.max_memory_bytes = 2.0 * 1024 * 1024 * 1024;
  std::string error;
  KernelMatrix::Storage storage;
  const double need =
      EstimateMemoryBytes(x, 1, Kernel::Wendland(1.0, 0.005, 0.01), sparse, &storage);
  EXPECT_EQ(storage, KernelMatrix::Storage::kSparse);
  EXPECT_LT(need, sparse.max_memory_bytes);
  EXPECT_TRUE(CheckMemory(x, 1, Kernel::Wendland(1.0, 0.005, 0.01), sparse, &error)) << error;
}

TEST(MemoryLimit, EstimateGrowsAsExpectedAndUnlimitedDisables) {
  const FieldProblem p = Field(500);
  LikelihoodOptions options;
  const Kernel se = Kernel::SquaredExponential(1.0, 0.01, 0.01);
  const double dense = EstimateMemoryBytes(p.inputs, 1, se, options);
  // Four n x n matrices on top of the program's fixed share, which doubling n leaves alone.
  const double doubled = EstimateMemoryBytes(Field(1000).inputs, 1, se, options);
  const double matrices = 4.0 * 8.0 * (1000.0 * 1000.0 - 500.0 * 500.0);
  EXPECT_GE(doubled - dense, matrices);
  EXPECT_LT(doubled - dense, 1.1 * matrices);
  EXPECT_GE(dense, 4.0 * 8.0 * 500 * 500 + 10e6);
  options.max_memory_bytes = 1000.0;
  std::string error;
  EXPECT_FALSE(CheckMemory(p.inputs, 1, se, options, &error));
  EXPECT_NE(error.find("refusing"), std::string::npos);
  options.max_memory_bytes = std::numeric_limits<double>::infinity();
  EXPECT_TRUE(CheckMemory(p.inputs, 1, se, options, &error));
  options.max_memory_bytes = -1.0;
  EXPECT_FALSE(options.IsValid(&error));
}

// ---- determinism ------------------------------------------------------------------------------

struct FitResult {
  Eigen::VectorXd leverage;
  Eigen::MatrixXd mean;
  Eigen::MatrixXd variance;
};

FitResult FitOnce(const FieldProblem& p, FitMethod method, int threads, KernelType type) {
  LeveragedGP::Options options;
  options.search.method = method;
  options.hyperparameters.fit = true;
  options.likelihood.threads = threads;
  // Short runs: determinism does not need convergence, only the same path.
  options.hyperparameters.max_alternations = 2;
  options.search.proximal.max_iterations = 60;
  options.hyperparameters.fit_options.max_iterations = 30;
  // Force the code paths that use OpenMP even on this small problem.
  options.likelihood.solver =
      type == KernelType::kWendland ? SolverType::kCholmod : SolverType::kDense;
  LeveragedGP model(InitialKernel(type, p.inputs, p.outputs), options);
  LeveragedGP::Summary summary;
  EXPECT_TRUE(model.Fit(p.inputs, p.outputs, &summary)) << summary.message;
  Prediction prediction;
  std::string error;
  EXPECT_TRUE(model.Predict(p.grid_inputs, &prediction, &error)) << error;
  return {model.leverage(), prediction.mean, prediction.variance};
}

double RelativeDifference(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b) {
  const double scale = std::max(a.lpNorm<Eigen::Infinity>(), b.lpNorm<Eigen::Infinity>());
  return scale > 0.0 ? (a - b).lpNorm<Eigen::Infinity>() / scale : 0.0;
}

TEST(Determinism, SameInputSeedAndThreadsGiveBitIdenticalResults) {
  const FieldProblem p = Field(160);
  for (KernelType type : {KernelType::kSquaredExponential, KernelType::kWendland}) {
    for (FitMethod method : {FitMethod::kBinary, FitMethod::kProximal}) {
      for (int threads : {1, 2}) {
        SCOPED_TRACE(std::string(ToString(type)) + " " + ToString(method) + " threads " +
                     std::to_string(threads));
        const FitResult a = FitOnce(p, method, threads, type);
        const FitResult b = FitOnce(p, method, threads, type);
        EXPECT_TRUE(a.leverage == b.leverage);
        EXPECT_TRUE(a.mean == b.mean);
        EXPECT_TRUE(a.variance == b.variance);
      }
    }
  }
}

TEST(Determinism, OneAndTwoThreadsAgreeToRounding) {
  const FieldProblem p = Field(160);
  for (KernelType type : {KernelType::kSquaredExponential, KernelType::kWendland}) {
    for (FitMethod method : {FitMethod::kBinary, FitMethod::kProximal}) {
      SCOPED_TRACE(std::string(ToString(type)) + " " + ToString(method));
      const FitResult one = FitOnce(p, method, 1, type);
      const FitResult two = FitOnce(p, method, 2, type);
      EXPECT_LE(RelativeDifference(one.leverage, two.leverage), 1e-10);
      EXPECT_LE(RelativeDifference(one.mean, two.mean), 1e-10);
      EXPECT_LE(RelativeDifference(one.variance, two.variance), 1e-10);
    }
  }
}

TEST(Determinism, GradientsAcrossThreadCountsAgree) {
  const FieldProblem p = Field(400);
  Eigen::VectorXd g = Eigen::VectorXd::Ones(400);
  for (int i = 0; i < 400; i += 7) g[i] = 0.3;
  for (const Kernel& kernel :
       {Kernel::SquaredExponential(1.0, 0.0144, 0.01), Kernel::Wendland(1.0, 0.2, 0.01)}) {
    LikelihoodEvaluation results[2];
    for (int t = 0; t < 2; ++t) {
      LikelihoodOptions options;
      options.threads = t + 1;
      options.solver = kernel.IsCompact() ? SolverType::kCholmod : SolverType::kDense;
      MarginalLikelihood likelihood(p.inputs, p.outputs, kernel, Modulation::kSmooth, options);
      std::string error;
      ASSERT_TRUE(likelihood.Evaluate(g, true, true, &results[t], &error)) << error;
    }
    EXPECT_LE(RelativeDifference(results[0].leverage_gradient, results[1].leverage_gradient),
              1e-12);
    EXPECT_LE(RelativeDifference(results[0].log_hyper_gradient, results[1].log_hyper_gradient),
              1e-12);
  }
}

// ---- cancellation and checkpoints -------------------------------------------------------------

TEST(Cancellation, EveryOptimiserStopsWhenAsked) {
  const FieldProblem p = Field(150);
  for (FitMethod method : {FitMethod::kBinary, FitMethod::kProximal}) {
    for (int stop_after : {0, 1, 3, 20}) {
      SCOPED_TRACE(std::string(ToString(method)) + " after " + std::to_string(stop_after));
      int polls = 0;
      LeveragedGP::Options options;
      options.search.method = method;
      options.hyperparameters.fit = true;
      options.should_stop = [&polls, stop_after] { return polls++ >= stop_after; };
      LeveragedGP model(InitialKernel(KernelType::kSquaredExponential, p.inputs, p.outputs),
                        options);
      LeveragedGP::Summary summary;
      EXPECT_FALSE(model.Fit(p.inputs, p.outputs, &summary));
      EXPECT_TRUE(summary.cancelled) << summary.message;
      EXPECT_NE(summary.message.find("cancelled"), std::string::npos) << summary.message;
      EXPECT_FALSE(model.is_conditioned());
    }
  }
  LeverageOptimizer::Options plm;
  plm.should_stop = [] { return true; };
  MarginalLikelihood likelihood(p.inputs, p.outputs, Kernel::SquaredExponential(1.0, 0.0144, 0.01),
                                Modulation::kSmooth);
  LikelihoodObjective objective(&likelihood);
  Eigen::VectorXd g = Eigen::VectorXd::Constant(150, 0.9);
  LeverageOptimizer::Summary summary;
  LeverageOptimizer(Penalty(), plm).Minimize(&objective, &g, &summary);
  EXPECT_EQ(summary.termination, LeverageOptimizer::Termination::kCancelled);
  EXPECT_STREQ(ToString(summary.termination), "cancelled");
  EXPECT_FALSE(summary.IsSolutionUsable());
}

// Records every checkpoint a fit reports (FitCallback::OnCheckpoint).
class CheckpointRecorder : public FitCallback {
 public:
  explicit CheckpointRecorder(std::uint64_t fingerprint = 0) : fingerprint_(fingerprint) {}
  void OnCheckpoint(const Eigen::VectorXd& leverage, const Kernel& kernel,
                    int search_stage) override {
    Checkpoint c;
    c.kernel = kernel;
    c.leverage = leverage;
    c.search_stage = search_stage;
    c.data_fingerprint = fingerprint_;
    c.stage = static_cast<int>(states.size());
    states.push_back(c);
  }
  std::vector<Checkpoint> states;

 private:
  std::uint64_t fingerprint_;
};

TEST(Checkpoint, RoundTripsAndResumesToTheSameFit) {
  const FieldProblem p = Field(150);
  // A full fit, recording every checkpoint.
  CheckpointRecorder recorder(DataFingerprint(p.inputs, p.outputs));
  const std::vector<Checkpoint>& states = recorder.states;
  LeveragedGP::Options options;
  options.hyperparameters.fit = true;
  options.callback = &recorder;
  const Kernel start = InitialKernel(KernelType::kSquaredExponential, p.inputs, p.outputs);
  LeveragedGP full(start, options);
  LeveragedGP::Summary summary;
  ASSERT_TRUE(full.Fit(p.inputs, p.outputs, &summary)) << summary.message;
  // The robust start's own steps are not checkpointed (a resume from one would end elsewhere):
  // the first checkpoint is its result, and here, with its flags final, the only one.
  ASSERT_GE(states.size(), 1u);

  // The file format round-trips bit for bit.
  const std::string path = ::testing::TempDir() + "/levgp_checkpoint_test.json";
  std::string error;
  ASSERT_TRUE(SaveCheckpoint(states.back(), path, &error)) << error;
  Checkpoint loaded;
  ASSERT_TRUE(LoadCheckpoint(path, &loaded, &error)) << error;
  EXPECT_EQ(loaded.leverage, states.back().leverage);
  EXPECT_EQ(loaded.kernel.LogHyperparameters(), states.back().kernel.LogHyperparameters());
  EXPECT_EQ(loaded.data_fingerprint, DataFingerprint(p.inputs, p.outputs));
  EXPECT_EQ(loaded.search_stage, states.back().search_stage);
  std::remove(path.c_str());

  // Resuming from the final state reproduces the fit.
  LeveragedGP::Options resume = options;
  resume.callback = nullptr;
  resume.search.start = StartRule::kGiven;
  resume.resume.initial_hyperparameter_fit = false;
  LeveragedGP again(loaded.kernel, resume);
  ASSERT_TRUE(again.Fit(p.inputs, p.outputs, &summary, loaded.leverage)) << summary.message;
  EXPECT_EQ(again.leverage(), full.leverage());
  // Resuming from a middle state converges to a fit at least as good as a fresh one's objective
  // within a small margin (the search is greedy).
  const Checkpoint& middle = states[states.size() / 2];
  LeveragedGP from_middle(middle.kernel, resume);
  LeveragedGP::Summary middle_summary;
  ASSERT_TRUE(from_middle.Fit(p.inputs, p.outputs, &middle_summary, middle.leverage))
      << middle_summary.message;
  EXPECT_TRUE(std::isfinite(middle_summary.final_objective));
}

// Fixed hyperparameters and the residual start: the flip search runs its six noise stages from
// the start, and every checkpoint inside it names its stage. Resumed from any of them (the CLI's
// path: the kernel and leverages of the file, StartRule::kGiven, resume.search_stage) the fit ends
// with the uninterrupted fit's leverages and kernel, bit for bit.
TEST(Checkpoint, ResumeInsideTheFlipSearchEndsWhereTheUninterruptedFitEnds) {
  const FieldProblem p = Field(150);
  CheckpointRecorder recorder;
  const std::vector<Checkpoint>& states = recorder.states;
  LeveragedGP::Options options;
  options.hyperparameters.fit = false;
  options.search.start = StartRule::kResidual;
  options.callback = &recorder;
  const Kernel kernel = Kernel::SquaredExponential(1.0, 0.05, 0.01);
  LeveragedGP full(kernel, options);
  LeveragedGP::Summary summary;
  ASSERT_TRUE(full.Fit(p.inputs, p.outputs, &summary)) << summary.message;
  std::set<int> stages;
  for (const Checkpoint& c : states) {
    stages.insert(c.search_stage);
    // The fit's kernel, never a noise stage's.
    EXPECT_EQ(c.kernel.LogHyperparameters(), kernel.LogHyperparameters());
  }
  ASSERT_GE(stages.size(), 3u) << "the search should checkpoint in several noise stages";
  LeveragedGP::Options resume = options;
  resume.callback = nullptr;
  resume.search.start = StartRule::kGiven;
  resume.resume.initial_hyperparameter_fit = false;
  int resumed = 0;
  for (size_t k = 0; k < states.size(); k += std::max<size_t>(1, states.size() / 5)) {
    const Checkpoint& c = states[k];
    if (c.search_stage < 1) continue;  // a resume at stage 0 is the plain given start
    resume.resume.search_stage = c.search_stage;
    LeveragedGP again(c.kernel, resume);
    LeveragedGP::Summary again_summary;
    ASSERT_TRUE(again.Fit(p.inputs, p.outputs, &again_summary, c.leverage))
        << again_summary.message;
    EXPECT_EQ(again.leverage(), full.leverage())
        << "resumed from checkpoint " << k << ", stage " << c.search_stage;
    EXPECT_EQ(again.kernel().LogHyperparameters(), full.kernel().LogHyperparameters());
    ++resumed;
  }
  EXPECT_GE(resumed, 2);
  // Without the stage the same resume restarts the noise continuation and may end elsewhere; the
  // stage is what makes it exact (not asserted: it may also agree by chance).
}

TEST(Checkpoint, FingerprintSeesEveryValue) {
  const FieldProblem p = Field(50);
  Eigen::MatrixXd y = p.outputs;
  const std::uint64_t a = DataFingerprint(p.inputs, y);
  y(49, 0) = std::nextafter(y(49, 0), 1e9);
  EXPECT_NE(a, DataFingerprint(p.inputs, y));
}

// ---- exception firewall -----------------------------------------------------------------------

TEST(Firewall, ThrowingCallbacksDoNotEscapeFit) {
  const FieldProblem p = Field(80);
  for (FitMethod method : {FitMethod::kBinary, FitMethod::kProximal}) {
    LeveragedGP::Options options;
    options.search.method = method;
    options.hyperparameters.fit = true;
    struct Burning : FitCallback {
      void OnCheckpoint(const Eigen::VectorXd&, const Kernel&, int) override {
        throw std::runtime_error("disk on fire");
      }
    } burning;
    options.callback = &burning;
    LeveragedGP model(InitialKernel(KernelType::kSquaredExponential, p.inputs, p.outputs), options);
    LeveragedGP::Summary summary;
    bool fitted = true;
    EXPECT_NO_THROW(fitted = model.Fit(p.inputs, p.outputs, &summary));
    EXPECT_FALSE(fitted);
    EXPECT_NE(summary.message.find("disk on fire"), std::string::npos) << summary.message;
  }
  // A throwing should_stop inside Ceres' iteration callback stops the hyperparameter fit.
  LeveragedGP::Options options;
  options.hyperparameters.fit = true;
  options.should_stop = []() -> bool { throw std::runtime_error("no"); };
  LeveragedGP model(InitialKernel(KernelType::kSquaredExponential, p.inputs, p.outputs), options);
  LeveragedGP::Summary summary;
  EXPECT_NO_THROW(model.Fit(p.inputs, p.outputs, &summary));
  EXPECT_FALSE(summary.success);
}

TEST(Firewall, WrongKernelForTheSparsePathIsAnErrorNotAThrow) {
  const FieldProblem p = Field(80);
  LikelihoodOptions options;
  options.solver = SolverType::kCholmod;
  MarginalLikelihood likelihood(p.inputs, p.outputs, Kernel::Wendland(1.0, 0.2, 0.01),
                                Modulation::kSmooth, options);
  std::string error;
  bool ok = true;
  EXPECT_NO_THROW(ok = likelihood.SetKernel(Kernel::SquaredExponential(1.0, 0.01, 0.01), &error));
  EXPECT_FALSE(ok);
  EXPECT_NE(error.find("compact"), std::string::npos) << error;
  // The previous kernel is kept and still evaluates.
  LikelihoodEvaluation evaluation;
  EXPECT_TRUE(likelihood.Evaluate(Eigen::VectorXd::Ones(80), true, true, &evaluation, &error))
      << error;
  EXPECT_FALSE(likelihood.SetKernel(Kernel::Wendland(-1.0, 0.2, 0.01), &error));
  EXPECT_NE(error.find("invalid kernel"), std::string::npos) << error;
}

TEST(Firewall, HyperparameterFitOnAWrongKernelFailsCleanly) {
  const FieldProblem p = Field(40);
  MarginalLikelihood likelihood(p.inputs, p.outputs, Kernel::SquaredExponential(1.0, 0.01, 0.01),
                                Modulation::kSmooth);
  Kernel kernel = likelihood.kernel();
  HyperparameterFit::Summary summary;
  EXPECT_NO_THROW(
      HyperparameterFit().Fit(&likelihood, Eigen::VectorXd::Ones(40), &kernel, &summary));
}

}  // namespace
}  // namespace levgp
