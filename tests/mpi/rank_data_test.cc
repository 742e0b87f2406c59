// Data read on the ranks (io/rank_data.h) under mpirun: each rank reads its part of the file, the
// blocks are what ReadCsv reads, errors name the line ReadCsv names, and a likelihood over the
// ranks' samples equals the one over the same samples given to rank 0.
#include "levgp/io/rank_data.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "levgp/io/dataset_io.h"
#include "levgp/io/model_io.h"
#include "levgp/kernels/kernel.h"
#include "levgp/kernels/neighbour_search.h"
#include "levgp/likelihood/marginal_likelihood.h"
#include "levgp/linalg/rank_samples.h"
#include "levgp/linalg/rank_tasks.h"
#include "levgp/model/leveraged_gp.h"
#include "levgp/optim/hyperparameter_fit.h"
#include "support/random_points.h"
#include "support/temp_dir.h"

namespace levgp {
namespace {

// A test's own rank task: every rank's block of the handle rank 0 broadcasts, gathered on rank 0
// as rows of [x, y, leverage] in rank order (which is file order).
Eigen::MatrixXd g_gathered;

void GatherBlocksOf(long long handle) {
  const RankBlock* block = FindRankBlock(static_cast<int>(handle));
  std::vector<double> rows;
  const int width = block->dims + block->outputs + 1;
  for (int r = 0; r < block->rows(); ++r) {
    for (int c = 0; c < block->dims; ++c) rows.push_back(block->inputs[r * block->dims + c]);
    for (int o = 0; o < block->outputs; ++o) rows.push_back(block->values[r * block->outputs + o]);
    rows.push_back(block->leverage.empty() ? 1.0 : block->leverage[r]);
  }
  const std::vector<double> all = GatherValues(rows);
  const std::vector<double> firsts = GatherValues({static_cast<double>(block->first_row)});
  const std::vector<double> counts = GatherValues({static_cast<double>(block->rows())});
  if (RankIndex() != 0) return;
  // The blocks are consecutive and in rank order.
  double expected = 0.0;
  for (int r = 0; r < RankCount(); ++r) {
    EXPECT_EQ(firsts[r], expected) << "rank " << r;
    expected += counts[r];
  }
  g_gathered =
      Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
          all.data(), static_cast<Eigen::Index>(all.size() / width), width);
}

void GatherBlocks() {
  long long handle = 0;
  BroadcastValue(&handle);
  GatherBlocksOf(handle);
}

constexpr int kGatherTask = 90;
[[maybe_unused]] const bool kGatherRegistered =
    (RegisterRankTask(kGatherTask, &GatherBlocks), true);

Eigen::MatrixXd Gathered(int handle) {
  StartRankTask(kGatherTask);
  long long value = handle;
  BroadcastValue(&value);
  GatherBlocksOf(value);
  return g_gathered;
}

class RankDataTest : public testing_support::TempDirTest {
 protected:
  RankDataTest() : TempDirTest("levgp_rank_data") {}

  // n rows of x1, x2 (the unit square), y1, y2 (a field and a scaled copy) and g in [0.3, 1].
  std::string WriteField(int n, Eigen::MatrixXd* table) {
    const Eigen::MatrixXd x = testing_support::RandomPoints(n, 2, 11);
    table->resize(n, 5);
    for (int i = 0; i < n; ++i) {
      const double field =
          std::sin(6.0 * x(i, 0)) * std::cos(4.0 * x(i, 1)) + (i % 9 == 4 ? 2.0 : 0.0);
      (*table)(i, 0) = x(i, 0);
      (*table)(i, 1) = x(i, 1);
      (*table)(i, 2) = 3.0 + field;
      (*table)(i, 3) = -0.5 * field;
      (*table)(i, 4) = 0.3 + 0.7 * std::abs(std::cos(1.7 * i));
    }
    const std::string path = Path("field.csv");
    std::string error;
    EXPECT_TRUE(WriteCsv(path, {"x1", "x2", "y1", "y2", "g"}, *table, &error)) << error;
    return path;
  }

  // WriteField's n rows read on the ranks (inputs x1, x2; outputs y1, y2), and the same inputs
  // and outputs here.
  void ReadField(int n, RankSamples* samples, Eigen::MatrixXd* x, Eigen::MatrixXd* y) {
    Eigen::MatrixXd table;
    const std::string path = WriteField(n, &table);
    std::string error;
    ASSERT_TRUE(ReadCsvOnRanks({path, {"x1", "x2"}, {"y1", "y2"}, ""}, samples, &error)) << error;
    *x = table.leftCols(2);
    *y = table.middleCols(2, 2);
  }

  // ReadCsvOnRanks's message for `content`, with ReadCsv's for comparison.
  void ExpectSameError(const std::string& content, const std::string& leverage = "") {
    const std::string path = WriteText("bad.csv", content);
    RankDataRequest request{path, {"x"}, {"y"}, leverage};
    RankSamples samples;
    std::string error;
    EXPECT_FALSE(ReadCsvOnRanks(request, &samples, &error)) << content;
    EXPECT_EQ(samples.handle, 0);
    Table table;
    std::string expected;
    Eigen::MatrixXd unused;
    if (ReadCsv(path, &table, &expected)) {
      EXPECT_FALSE(SelectColumns(table, {"x"}, &unused, &expected) &&
                   SelectColumns(table, {"y"}, &unused, &expected))
          << "the leverage's range is checked below";
    }
    EXPECT_EQ(error, expected);
  }
};

TEST_F(RankDataTest, EachRankReadsItsPartAndTheBlocksAreTheFile) {
  Eigen::MatrixXd table;
  const std::string path = WriteField(3001, &table);
  RankDataRequest request{path, {"x2", "x1"}, {"y1"}, "g"};
  RankSamples samples;
  std::string error;
  ASSERT_TRUE(ReadCsvOnRanks(request, &samples, &error)) << error;
  EXPECT_NE(samples.handle, 0);
  EXPECT_EQ(samples.n, 3001);
  EXPECT_EQ(samples.dims, 2);
  EXPECT_EQ(samples.outputs, 1);
  EXPECT_TRUE(samples.has_leverage);
  const Eigen::MatrixXd gathered = Gathered(samples.handle);
  ASSERT_EQ(gathered.rows(), 3001);
  EXPECT_EQ(gathered.col(0), table.col(1));  // the order asked for, bit for bit
  EXPECT_EQ(gathered.col(1), table.col(0));
  EXPECT_EQ(gathered.col(2), table.col(2));
  EXPECT_EQ(gathered.col(3), table.col(4));
  DropRankSamples(samples.handle);
  EXPECT_EQ(FindRankBlock(samples.handle), nullptr);
}

TEST_F(RankDataTest, ErrorsNameTheLineReadCsvNames) {
  // Lines long enough that the defects near the end lie in the last rank's part.
  std::string rows;
  for (int i = 0; i < 400; ++i)
    rows += std::to_string(i * 0.001) + "," + std::to_string(std::sin(i)) + "\n";
  ExpectSameError("x,y\n" + rows + "0.5,oops\n" + rows);
  ExpectSameError("x,y\n" + rows + rows + "1,2,3\n");
  ExpectSameError("x,y\n" + rows + "\n" + rows);
  ExpectSameError("x,y\n");
  ExpectSameError("a,b\n" + rows);  // no column 'x'
  ExpectSameError(std::string());
  // A leverage outside [-1, 1] in a later part: LoadData's message.
  const std::string path =
      WriteText("g.csv", "x,y,g\n" + std::string("0.1,0.2,1\n") + "0.3,0.4,0.5\n" +
                             std::string(2000, ' ') + "0.5,0.6,1.5\n");
  RankSamples samples;
  std::string error;
  EXPECT_FALSE(ReadCsvOnRanks({path, {"x"}, {"y"}, "g"}, &samples, &error));
  EXPECT_EQ(error, path + ":4:3: leverage 1.5 in column 'g' is outside [-1, 1]");
  EXPECT_FALSE(ReadCsvOnRanks({path, {"x"}, {"y"}, "h"}, &samples, &error));
  EXPECT_NE(error.find("no column 'h'"), std::string::npos) << error;
}

double RelativeDifference(const Eigen::VectorXd& a, const Eigen::VectorXd& b) {
  return (a - b).lpNorm<Eigen::Infinity>() / b.lpNorm<Eigen::Infinity>();
}

TEST_F(RankDataTest, LikelihoodOverTheRanksSamplesEqualsTheOneOverSamplesGivenHere) {
  RankSamples samples;
  Eigen::MatrixXd x, read;
  ASSERT_NO_FATAL_FAILURE(ReadField(2500, &samples, &x, &read));
  std::string error;
  const Eigen::RowVectorXd offset = (Eigen::RowVectorXd(2) << 3.0, 0.25).finished();
  const Eigen::MatrixXd y = read.rowwise() - offset;
  Kernel kernel = Kernel::Wendland(1.0, 0.08, 0.05, 1);
  kernel.set_input_scales({1.0, 1.3});
  LikelihoodOptions options;
  options.solver = SolverType::kMumps;
  options.mumps_min_samples = 0;
  options.gradient = GradientMethod::kStochastic;
  options.probes = 10;
  options.seed = 3;
  for (Modulation modulation : {Modulation::kSmooth, Modulation::kLinear}) {
    MarginalLikelihood on_ranks(samples, kernel, modulation, options, offset);
    MarginalLikelihood here(x, y, kernel, modulation, options);
    EXPECT_TRUE(on_ranks.samples_on_ranks());
    EXPECT_EQ(on_ranks.num_samples(), 2500);
    EXPECT_EQ(on_ranks.num_outputs(), 2);
    EXPECT_STREQ(on_ranks.solver_name(), "mumps");
    for (int evaluation = 0; evaluation < 3; ++evaluation) {
      if (evaluation == 2) {
        // A wider support: a new pattern, analysed again from the ranks' blocks.
        Kernel wider = kernel;
        wider.set_support_radius(0.1);
        ASSERT_TRUE(on_ranks.SetKernel(wider, &error)) << error;
        ASSERT_TRUE(here.SetKernel(wider, &error)) << error;
      }
      Eigen::VectorXd leverage(x.rows());
      for (int i = 0; i < x.rows(); ++i)
        leverage[i] = i % 9 == evaluation ? 0.0 : 0.7 + 0.3 * std::cos(i + evaluation);
      LikelihoodEvaluation a, b;
      ASSERT_TRUE(on_ranks.Evaluate(leverage, true, true, &a, &error)) << error;
      ASSERT_TRUE(here.Evaluate(leverage, true, true, &b, &error)) << error;
      EXPECT_NEAR(a.log_marginal_likelihood, b.log_marginal_likelihood,
                  1e-10 * std::abs(b.log_marginal_likelihood));
      EXPECT_LT(RelativeDifference(a.leverage_gradient, b.leverage_gradient), 1e-10);
      EXPECT_LT(RelativeDifference(a.leverage_gradient_stderr, b.leverage_gradient_stderr), 1e-10);
      EXPECT_LT(RelativeDifference(a.log_hyper_gradient, b.log_hyper_gradient), 1e-10);
      EXPECT_LT(RelativeDifference(on_ranks.alpha().col(1), here.alpha().col(1)), 1e-10);
    }
    // Nothing of the data is here.
    EXPECT_EQ(on_ranks.kernel_matrix().inputs().rows(), 0);
    EXPECT_EQ(on_ranks.outputs().rows(), 0);
    EXPECT_FALSE(on_ranks.kernel_matrix().sparse_base_built());
  }
  // The exact gradient would need the samples here: refused, saying what to use.
  options.gradient = GradientMethod::kExact;
  MarginalLikelihood exact(samples, kernel, Modulation::kSmooth, options, offset);
  LikelihoodEvaluation evaluation;
  EXPECT_TRUE(exact.Evaluate(Eigen::VectorXd::Ones(2500), false, false, &evaluation, &error))
      << error;
  EXPECT_FALSE(exact.Evaluate(Eigen::VectorXd::Ones(2500), true, false, &evaluation, &error));
  EXPECT_NE(error.find("stochastic"), std::string::npos) << error;
  // A global kernel, another solver, a missing handle: clear errors, not a crash.
  options.gradient = GradientMethod::kStochastic;
  MarginalLikelihood se(samples, Kernel::SquaredExponential(1.0, 0.01, 0.05), Modulation::kSmooth,
                        options);
  EXPECT_FALSE(se.Evaluate(Eigen::VectorXd::Ones(2500), false, false, &evaluation, &error));
  EXPECT_NE(error.find("compact"), std::string::npos) << error;
  options.solver = SolverType::kCholmod;
  MarginalLikelihood cholmod(samples, kernel, Modulation::kSmooth, options);
  EXPECT_FALSE(cholmod.Evaluate(Eigen::VectorXd::Ones(2500), false, false, &evaluation, &error));
  EXPECT_NE(error.find("mumps"), std::string::npos) << error;
  DropRankSamples(samples.handle);
}

// The robust fit over the ranks' samples (given hyperparameters, the flip search) ends with the
// leverages of the single-process CHOLMOD fit, and what it writes loads in one process as the
// single-process model does; the statistics the fit asks of the ranks are the one-process ones.
TEST_F(RankDataTest, FitOverTheRanksSamplesEqualsTheFitInOneProcess) {
  RankSamples samples;
  Eigen::MatrixXd x, y;
  ASSERT_NO_FATAL_FAILURE(ReadField(3000, &samples, &x, &y));
  std::string error;

  // The median LeveragedGP centres on, the flip search's output variance, the fingerprint.
  for (long long k : {0LL, 1LL, 1499LL, 1500LL, 2999LL}) {
    const std::vector<double> ranked = OutputOrderStatistics(samples, k);
    for (int o = 0; o < 2; ++o) {
      std::vector<double> column(y.col(o).data(), y.col(o).data() + y.rows());
      std::nth_element(column.begin(), column.begin() + k, column.end());
      EXPECT_EQ(ranked[o], column[k]) << "k " << k << " output " << o;
    }
  }
  const Eigen::RowVectorXd offset = (Eigen::RowVectorXd(2) << 3.2, -0.1).finished();
  LikelihoodOptions options;
  options.solver = SolverType::kMumps;
  const Kernel kernel = Kernel::Wendland(1.0, 0.06, 0.01, 1);
  MarginalLikelihood local(x, y.rowwise() - offset, kernel, Modulation::kSmooth, options);
  MarginalLikelihood ranked(samples, kernel, Modulation::kSmooth, options, offset);
  EXPECT_NEAR(ranked.OutputVariance(), local.OutputVariance(), 1e-14 * local.OutputVariance());
  EXPECT_EQ(DataFingerprint(samples), DataFingerprint(x, y));

  LeveragedGP::Options fit;
  fit.model.output_scale = OutputScale::kShared;  // the ranks' samples share one scale
  fit.hyperparameters.fit = false;
  fit.seed = 4;
  fit.likelihood.solver = SolverType::kMumps;
  LeveragedGP on_ranks(kernel, fit);
  LeveragedGP::Summary summary;
  ASSERT_TRUE(on_ranks.Fit(samples, &summary)) << summary.message;
  EXPECT_EQ(summary.solver, "mumps");
  EXPECT_EQ(on_ranks.inputs().rows(), 0);
  fit.likelihood.solver = SolverType::kCholmod;
  LeveragedGP here(kernel, fit);
  LeveragedGP::Summary here_summary;
  ASSERT_TRUE(here.Fit(x, y, &here_summary)) << here_summary.message;
  EXPECT_EQ(on_ranks.output_offset(), here.output_offset());
  const int flagged = static_cast<int>((here.leverage().array() < 0.5).count());
  EXPECT_GT(flagged, 100);  // the spikes of WriteField
  EXPECT_EQ(on_ranks.leverage(), here.leverage());
  EXPECT_NEAR(summary.final_objective, here_summary.final_objective,
              1e-10 * std::abs(here_summary.final_objective));

  // Prediction needs the training data here; the saved model has it.
  Prediction prediction;
  EXPECT_FALSE(on_ranks.Predict(x.topRows(3), &prediction, &error));
  EXPECT_NE(error.find("ranks"), std::string::npos) << error;
  ModelMetadata meta;
  meta.input_columns = {"x1", "x2"};
  meta.output_columns = {"y1", "y2"};
  EXPECT_FALSE(SaveModel(on_ranks, meta, Path("wrong.json"), &error));
  ASSERT_TRUE(SaveModelFromRanks(on_ranks, meta, Path("ranks.json"), &error)) << error;
  ASSERT_TRUE(SaveModel(here, meta, Path("here.json"), &error)) << error;
  std::unique_ptr<LeveragedGP> a, b;
  ASSERT_TRUE(LoadModel(Path("ranks.json"), &a, nullptr, &error)) << error;
  ASSERT_TRUE(LoadModel(Path("here.json"), &b, nullptr, &error)) << error;
  EXPECT_EQ(a->inputs(), x);
  EXPECT_EQ(a->outputs(), y);
  EXPECT_EQ(a->leverage(), b->leverage());
  Prediction pa, pb;
  ASSERT_TRUE(a->Predict(x.topRows(20), &pa, &error)) << error;
  ASSERT_TRUE(b->Predict(x.topRows(20), &pb, &error)) << error;
  EXPECT_LT((pa.mean - pb.mean).cwiseAbs().maxCoeff(), 1e-10);
  EXPECT_EQ(ListDir().size(), 3u) << "a temporary file was left";  // the data and two models
  DropRankSamples(samples.handle);
}

// The k nearest other rows of `points` to row i by (squared distance, row), in one process.
std::vector<int> NearestByBruteForce(const Eigen::MatrixXd& points, int i, int k) {
  std::vector<std::pair<double, int>> all;
  for (int j = 0; j < points.rows(); ++j) {
    if (j == i) continue;
    double squared = 0.0;
    for (int c = 0; c < points.cols(); ++c)
      squared += (points(j, c) - points(i, c)) * (points(j, c) - points(i, c));
    all.emplace_back(squared, j);
  }
  std::sort(all.begin(), all.end());
  std::vector<int> nearest;
  for (int p = 0; p < k && p < static_cast<int>(all.size()); ++p) nearest.push_back(all[p].second);
  return nearest;
}

TEST_F(RankDataTest, RowsNearestAndNeighbourMediansOnTheRanksEqualThoseInOneProcess) {
  const int n = 1500;
  RankSamples samples;
  Eigen::MatrixXd x, y;
  ASSERT_NO_FATAL_FAILURE(ReadField(n, &samples, &x, &y));
  std::string error;

  Eigen::MatrixXd rows_x, rows_y;
  GatherRankRows(samples, {0, 7, 499, 500, 1001, 1499}, &rows_x, &rows_y);
  ASSERT_EQ(rows_x.rows(), 6);
  const int expected[] = {0, 7, 499, 500, 1001, 1499};
  for (int r = 0; r < 6; ++r) {
    EXPECT_EQ(rows_x.row(r), x.row(expected[r]));
    EXPECT_EQ(rows_y.row(r), y.row(expected[r]));
  }
  Eigen::RowVectorXd lower, upper;
  InputBounds(samples, &lower, &upper);
  EXPECT_EQ(lower, x.colwise().minCoeff());
  EXPECT_EQ(upper, x.colwise().maxCoeff());
  // The absolute deviations' order statistics a MAD takes.
  const std::vector<double> centre = {3.1, -0.2};
  for (long long k : {0LL, 749LL, 750LL, 1499LL}) {
    const std::vector<double> ranked = OutputOrderStatistics(samples, k, {0.5, 0.25}, centre);
    for (int o = 0; o < 2; ++o) {
      std::vector<double> column(n);
      for (int i = 0; i < n; ++i) column[i] = std::abs(y(i, o) - (o == 0 ? 0.5 : 0.25) - centre[o]);
      std::nth_element(column.begin(), column.begin() + k, column.end());
      EXPECT_EQ(ranked[o], column[k]) << "k " << k << " output " << o;
    }
  }

  // The nearest samples of a centre, in the inputs divided by the scales.
  const std::vector<double> scales = {0.5, 2.0};
  Eigen::MatrixXd scaled = x;
  scaled.col(0) /= 0.5;
  scaled.col(1) /= 2.0;
  for (int centre_row : {0, 777, 1499}) {
    const std::vector<long long> nearest =
        NearestSamples(samples, x.row(centre_row), scales, 40, centre_row);
    const std::vector<int> reference = NearestByBruteForce(scaled, centre_row, 40);
    ASSERT_EQ(nearest.size(), reference.size());
    for (size_t p = 0; p < nearest.size(); ++p) EXPECT_EQ(nearest[p], reference[p]) << p;
  }

  // The neighbour counts of the memory estimate, and the estimate itself.
  const Eigen::MatrixXd queries = x.topRows(40);
  const std::vector<long long> counts = CountWithin(samples, queries, scales, 0.1);
  const Eigen::MatrixXd scaled_queries = queries * Eigen::Vector2d(2.0, 0.5).asDiagonal();
  const SparseMatrix near = RadiusSearch(scaled).Cross(scaled_queries, 0.1);
  for (int q = 0; q < 40; ++q)
    EXPECT_EQ(counts[q], near.outerIndexPtr()[q + 1] - near.outerIndexPtr()[q]) << q;
  LikelihoodOptions options;
  options.solver = SolverType::kMumps;
  const Kernel wide = Kernel::Wendland(1.0, 0.08, 0.01, 1);
  EXPECT_EQ(EstimateMemoryBytes(samples, wide), EstimateMemoryBytes(x, 2, wide, options));
  EXPECT_TRUE(CheckMemory(samples, wide, options, &error)) << error;
  options.max_memory_bytes = 1e6;
  EXPECT_FALSE(CheckMemory(samples, wide, options, &error));
  EXPECT_NE(error.find(RankCount() > 1 ? "on each of " + std::to_string(RankCount()) + " ranks"
                                       : std::string("refusing a problem of n = 1500")),
            std::string::npos)
      << error;
  options.max_memory_bytes = 0.0;

  // The robust start's local spread statistic, from each rank's own nearest and its neighbours'.
  MarginalLikelihood ranked(samples, Kernel::Wendland(1.0, 0.08, 0.01, 1), Modulation::kSmooth,
                            options, Eigen::RowVectorXd::Zero(2));
  LikelihoodEvaluation evaluation;
  ASSERT_TRUE(ranked.Evaluate(Eigen::VectorXd::Ones(n), false, false, &evaluation, &error))
      << error;
  NeighbourMedianQuery query;
  query.values = Eigen::VectorXd(n);
  query.flags.resize(n);
  for (int i = 0; i < n; ++i) {
    query.values[i] = std::abs(std::sin(3.3 * i));
    query.flags[i] = i % 5 == 0 ? 0 : 1;
  }
  for (int k : {1, 30, 100}) {
    query.k = k;
    Eigen::VectorXd medians;
    ASSERT_TRUE(ranked.NeighbourMedians(query, &medians, &error)) << error;
    ASSERT_EQ(medians.size(), n);
    int compared = 0;
    for (int i = 0; i < n; ++i) {
      std::vector<double> values;
      const std::vector<int> nearest = NearestByBruteForce(x, i, k);
      for (int j : nearest)
        if (query.flags[j]) values.push_back(query.values[j]);
      if (4 * values.size() < nearest.size() || values.empty()) {
        EXPECT_TRUE(std::isnan(medians[i])) << i;
        continue;
      }
      std::nth_element(values.begin(), values.begin() + values.size() / 2, values.end());
      EXPECT_EQ(medians[i], values[values.size() / 2]) << "k " << k << " sample " << i;
      ++compared;
    }
    EXPECT_GT(compared, n / 2);
  }
  DropRankSamples(samples.handle);
}

TEST_F(RankDataTest, RobustFitOverTheRanksSamplesEqualsTheRobustFitInOneProcess) {
  RankSamples samples;
  Eigen::MatrixXd x, y;
  ASSERT_NO_FATAL_FAILURE(ReadField(3000, &samples, &x, &y));
  std::string error;

  // The data-driven start: the same kernel but for the variance's rounding.
  const Kernel start = InitialKernel(KernelType::kWendland, x, y);
  const Kernel ranked_start = InitialKernel(KernelType::kWendland, samples);
  EXPECT_EQ(ranked_start.support_radius(), start.support_radius());
  EXPECT_NEAR(ranked_start.signal_variance(), start.signal_variance(),
              1e-13 * start.signal_variance());
  EXPECT_EQ(RadiusForNeighbours(samples, start, 150.0), RadiusForNeighbours(x, start, 150.0));

  // The default robust fit, its steps on 500 samples: few enough neighbours there that the
  // subsample is drawn in windows of nearest samples, found on the ranks.
  LeveragedGP::Options fit;
  fit.model.output_scale = OutputScale::kShared;  // the ranks' samples share one scale
  fit.hyperparameters.fit = true;
  fit.hyperparameters.subsample = 500;
  fit.robust_start.on_every_sample = false;  // the subsampled steps first; every sample below
  fit.seed = 3;
  fit.likelihood.solver = SolverType::kMumps;
  LeveragedGP on_ranks(start, fit);
  LeveragedGP::Summary summary;
  ASSERT_TRUE(on_ranks.Fit(samples, &summary)) << summary.message;
  EXPECT_EQ(on_ranks.inputs().rows(), 0);
  fit.likelihood.solver = SolverType::kCholmod;
  LeveragedGP here(start, fit);
  LeveragedGP::Summary here_summary;
  ASSERT_TRUE(here.Fit(x, y, &here_summary)) << here_summary.message;
  EXPECT_EQ(summary.robust.samples, 500);
  EXPECT_EQ(summary.robust.steps, here_summary.robust.steps);
  EXPECT_EQ(summary.robust.trimmed_per_step, here_summary.robust.trimmed_per_step);
  const Eigen::VectorXd a = on_ranks.kernel().LogHyperparameters(),
                        b = here.kernel().LogHyperparameters();
  ASSERT_EQ(a.size(), b.size());
  for (Eigen::Index h = 0; h < a.size(); ++h) EXPECT_NEAR(a[h], b[h], 1e-9) << h;
  const int flagged = static_cast<int>((here.leverage().array() < 0.5).count());
  EXPECT_GT(flagged, 200);  // the spikes of WriteField (every ninth sample)
  EXPECT_EQ(on_ranks.leverage(), here.leverage());
  ASSERT_EQ(summary.robust.scores.size(), here_summary.robust.scores.size());
  EXPECT_LT((summary.robust.scores - here_summary.robust.scores).cwiseAbs().maxCoeff(), 1e-8);

  // The steps on every sample (the default): the samples gathered from the ranks, the
  // nearest-neighbour conditionals spread over them again, the one-process fit to the bit.
  fit.robust_start.on_every_sample = true;
  fit.likelihood.solver = SolverType::kMumps;
  LeveragedGP every_on_ranks(start, fit);
  ASSERT_TRUE(every_on_ranks.Fit(samples, &summary)) << summary.message;
  fit.likelihood.solver = SolverType::kCholmod;
  LeveragedGP every_here(start, fit);
  ASSERT_TRUE(every_here.Fit(x, y, &here_summary)) << here_summary.message;
  EXPECT_TRUE(summary.robust.on_every_sample);
  EXPECT_EQ(summary.robust.samples, 3000);
  EXPECT_EQ(every_on_ranks.kernel().LogHyperparameters(), every_here.kernel().LogHyperparameters());
  EXPECT_EQ(every_on_ranks.leverage(), every_here.leverage());
  EXPECT_GT((every_here.leverage().array() < 0.5).count(), 200);
  fit.robust_start.on_every_sample = false;

  // Without the robust start: the plain GP's maximum likelihood, then the flip search alternating
  // with refits, every one on the subsample gathered from the ranks.
  fit.hyperparameters.robust_start = false;
  fit.hyperparameters.max_alternations = 2;
  fit.search.flip.noise_stages = 2;
  LeveragedGP refits_here(start, fit);
  ASSERT_TRUE(refits_here.Fit(x, y, &here_summary)) << here_summary.message;
  fit.likelihood.solver = SolverType::kMumps;
  LeveragedGP refits(start, fit);
  ASSERT_TRUE(refits.Fit(samples, &summary)) << summary.message;
  EXPECT_GE(here_summary.hyperparameters.size(), 2u);
  EXPECT_EQ(summary.hyperparameters.size(), here_summary.hyperparameters.size());
  EXPECT_EQ(refits.leverage(), refits_here.leverage());
  const Eigen::VectorXd c = refits.kernel().LogHyperparameters(),
                        e = refits_here.kernel().LogHyperparameters();
  for (Eigen::Index h = 0; h < c.size(); ++h) EXPECT_NEAR(c[h], e[h], 1e-8) << h;

  // A fit too small for the fits' subsample (groups are refused by the CLI: Fit on the ranks
  // takes none).
  fit.hyperparameters.subsample = 3000;
  LeveragedGP small(start, fit);
  EXPECT_FALSE(small.Fit(samples, &summary));
  EXPECT_NE(summary.message.find("subsample"), std::string::npos) << summary.message;
  DropRankSamples(samples.handle);
}

TEST_F(RankDataTest, ProximalFitOverTheRanksSamplesEqualsTheProximalFitInOneProcess) {
  RankSamples samples;
  Eigen::MatrixXd x, y;
  ASSERT_NO_FATAL_FAILURE(ReadField(3000, &samples, &x, &y));
  std::string error;
  // PLM with the residual start (leave-one-out residuals: alpha and diag(K^-1), both on the
  // ranks) and stochastic gradients, whose probes are the same in both.
  const Kernel kernel = Kernel::Wendland(1.0, 0.06, 0.01, 1);
  LeveragedGP::Options fit;
  fit.model.output_scale = OutputScale::kShared;  // the ranks' samples share one scale
  fit.search.method = FitMethod::kProximal;
  fit.hyperparameters.fit = false;
  fit.search.proximal.max_iterations = 10;
  fit.likelihood.gradient = GradientMethod::kStochastic;
  fit.likelihood.probes = 16;
  fit.likelihood.seed = 7;
  fit.likelihood.solver = SolverType::kMumps;
  LeveragedGP on_ranks(kernel, fit);
  LeveragedGP::Summary summary;
  ASSERT_TRUE(on_ranks.Fit(samples, &summary)) << summary.message;
  fit.likelihood.solver = SolverType::kCholmod;
  LeveragedGP here(kernel, fit);
  LeveragedGP::Summary here_summary;
  ASSERT_TRUE(here.Fit(x, y, &here_summary)) << here_summary.message;
  const double moved = (here.leverage().array() - 1.0).abs().maxCoeff();
  EXPECT_GT(moved, 0.1);  // PLM moved some leverages away from 1
  EXPECT_LT((on_ranks.leverage() - here.leverage()).cwiseAbs().maxCoeff(), 1e-8);
  EXPECT_NEAR(summary.final_objective, here_summary.final_objective,
              1e-10 * std::abs(here_summary.final_objective));
  DropRankSamples(samples.handle);
}

}  // namespace
}  // namespace levgp
