// A policy learned from demonstrations of which some are bad: the robot-learning use of levgp.
//
// The expert steers a 2-D point towards the origin along a swirl, action = -K x with a rotation;
// each demonstration is a short trajectory of (state, action) pairs. A share of the demonstrators
// were careless and moved the stick at random. The fit gives every pair a leverage; a demonstration
// is flagged when most of its pairs are. The program prints the demonstrations it flagged and how
// far the learned policy is from the expert's on fresh states.
#include <cmath>
#include <cstdio>
#include <random>

#include "levgp/levgp.h"

namespace {

Eigen::Vector2d Expert(const Eigen::Vector2d& x) {
  Eigen::Matrix2d gain;
  gain << 0.8, -0.5, 0.5, 0.8;  // a contracting swirl
  return -gain * x;
}

}  // namespace

int main() {
  const int demonstrations = 24, steps = 8, bad_every = 5;  // demonstrations 0, 5, 10, ... are bad
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> start(-1.0, 1.0);
  std::normal_distribution<double> noise(0.0, 0.02);

  const int n = demonstrations * steps;
  Eigen::MatrixXd states(n, 2), actions(n, 2);
  for (int d = 0; d < demonstrations; ++d) {
    Eigen::Vector2d x(start(rng), start(rng));
    const bool bad = d % bad_every == 0;
    for (int s = 0; s < steps; ++s) {
      const int row = d * steps + s;
      Eigen::Vector2d a = Expert(x);
      if (bad) a = Eigen::Vector2d(start(rng), start(rng));  // a careless operator
      states.row(row) = x.transpose();
      actions.row(row) = a.transpose() + Eigen::RowVector2d(noise(rng), noise(rng));
      x += 0.2 * Expert(x);  // the trajectory follows the expert's dynamics
    }
  }

  // One leverage per (state, action) pair, shared by both action dimensions (two outputs, one K),
  // by the default binary flip search, alternating with the kernel hyperparameters (started from
  // the data-driven guess).
  levgp::LeveragedGP::Options options;
  options.hyperparameters.fit = true;
  levgp::LeveragedGP policy(
      levgp::InitialKernel(levgp::KernelType::kSquaredExponential, states, actions), options);
  levgp::LeveragedGP::Summary summary;
  if (!policy.Fit(states, actions, &summary)) {
    std::fprintf(stderr, "fit failed: %s\n", summary.message.c_str());
    return 1;
  }
  std::printf("%s\n", summary.BriefReport().c_str());

  std::printf("flagged samples (leverage < 0.5):");
  for (int i = 0; i < n; ++i)
    if (policy.leverage()[i] < 0.5) std::printf(" %d", i);
  std::printf("\n");
  int wrong = 0;
  std::printf("demonstration mean-leverage truth\n");
  for (int d = 0; d < demonstrations; ++d) {
    const double g = policy.leverage().segment(d * steps, steps).mean();
    const bool bad = d % bad_every == 0;
    wrong += (g < 0.5) != bad;
    std::printf("%13d %13.3f %s%s\n", d, g, bad ? "bad " : "good", g < 0.5 ? "  <- flagged" : "");
  }

  Eigen::MatrixXd test(100, 2), expert(100, 2);
  for (int i = 0; i < 100; ++i) {
    const Eigen::Vector2d x(0.8 * start(rng), 0.8 * start(rng));
    test.row(i) = x.transpose();
    expert.row(i) = Expert(x).transpose();
  }
  levgp::Prediction prediction;
  std::string error;
  if (!policy.Predict(test, &prediction, &error)) {
    std::fprintf(stderr, "predict failed: %s\n", error.c_str());
    return 1;
  }
  const double rmse = std::sqrt((prediction.mean - expert).squaredNorm() / expert.size());
  std::printf("misclassified demonstrations: %d, action RMSE vs the expert: %.4f\n", wrong, rmse);
  // A sanity bound, far above what the fit reaches, so that a broken build fails loudly.
  return rmse < 0.3 ? 0 : 1;
}
