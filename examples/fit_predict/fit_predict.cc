// Fits a leveraged GP on columns of a CSV file and predicts at the rows of another (or the same)
// file, through the installed C++ API:
//   fit_predict DATA.csv INPUTS OUTPUT [TEST.csv]      e.g. fit_predict field.csv x1,x2 y
// Prints the fit summary, the flagged samples and the first predictions; exit code 1 on failure.
#include <cstdio>
#include <string>

#include "levgp/levgp.h"

int main(int argc, char** argv) {
  if (argc < 4) {
    std::fprintf(stderr, "usage: %s DATA.csv INPUTS OUTPUT [TEST.csv]\n", argv[0]);
    return 2;
  }
  std::printf("levgp %s (headers %s)\n", levgp::Version(), LEVGP_VERSION_STRING);
  std::string error;
  levgp::Table table;
  Eigen::MatrixXd inputs, outputs;
  if (!levgp::ReadCsv(argv[1], &table, &error) ||
      !levgp::SelectColumns(table, levgp::SplitList(argv[2]), &inputs, &error) ||
      !levgp::SelectColumns(table, {argv[3]}, &outputs, &error)) {
    std::fprintf(stderr, "error: %s\n", error.c_str());
    return 1;
  }

  // A data-driven starting kernel whose hyperparameters are fitted with the leverages.
  levgp::Kernel kernel =
      levgp::InitialKernel(levgp::KernelType::kSquaredExponential, inputs, outputs);
  levgp::LeveragedGP::Options options;
  options.hyperparameters.fit = true;
  levgp::LeveragedGP model(kernel, options);
  levgp::LeveragedGP::Summary summary;
  if (!model.Fit(inputs, outputs, &summary)) {
    std::fprintf(stderr, "fit failed: %s\n", summary.message.c_str());
    return 1;
  }
  std::printf("%s\n", summary.BriefReport().c_str());
  int flagged = 0;
  for (Eigen::Index i = 0; i < model.leverage().size(); ++i) flagged += model.leverage()[i] < 0.5;
  std::printf("flagged %d of %d samples (leverage < 0.5)\n", flagged,
              static_cast<int>(inputs.rows()));

  Eigen::MatrixXd test = inputs;
  if (argc > 4) {
    levgp::Table test_table;
    if (!levgp::ReadCsv(argv[4], &test_table, &error) ||
        !levgp::SelectColumns(test_table, levgp::SplitList(argv[2]), &test, &error)) {
      std::fprintf(stderr, "error: %s\n", error.c_str());
      return 1;
    }
  }
  levgp::Prediction prediction;
  if (!model.Predict(test, &prediction, &error)) {
    std::fprintf(stderr, "predict failed: %s\n", error.c_str());
    return 1;
  }
  std::printf("row mean variance\n");
  for (Eigen::Index r = 0; r < std::min<Eigen::Index>(5, test.rows()); ++r) {
    std::printf("%ld %.6f %.6f\n", static_cast<long>(r), prediction.mean(r, 0),
                prediction.variance(r, 0));
  }
  return 0;
}
