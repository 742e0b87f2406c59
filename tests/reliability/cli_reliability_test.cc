// The command line under interruption, checkpoints, memory limits and hostile flags (issue 6).
#include <fcntl.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <nlohmann/json.hpp>
#include <random>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "support/temp_dir.h"

namespace levgp {
namespace {

class CliReliability : public testing_support::TempDirTest {
 protected:
  CliReliability() : TempDirTest("levgp_reliability") {}

  std::string Field(const std::string& name, int n, unsigned seed = 1) {
    std::mt19937 engine(seed);
    std::uniform_real_distribution<double> u(0.0, 1.0);
    std::normal_distribution<double> noise(0.0, 0.05), outlier(0.0, 2.0);
    std::ostringstream text;
    text.precision(17);
    text << "x1,x2,y\n";
    for (int i = 0; i < n; ++i) {
      const double a = u(engine), b = u(engine);
      double y = std::sin(6 * a) * std::cos(4 * b) + noise(engine);
      if (u(engine) < 0.15) y = outlier(engine);
      text << a << "," << b << "," << y << "\n";
    }
    const std::string path = Path(name);
    std::ofstream(path) << text.str();
    return path;
  }

  // Starts the CLI with stderr to a file; returns the pid. address_space_limit > 0: the child's
  // RLIMIT_AS (ulimit -v) in bytes.
  pid_t Start(const std::vector<std::string>& args, const std::string& err_path,
              rlim_t address_space_limit = 0) {
    const pid_t pid = fork();
    if (pid == 0) {
      if (address_space_limit > 0) {
        const struct rlimit limit = {address_space_limit, address_space_limit};
        setrlimit(RLIMIT_AS, &limit);
      }
      const int fd = open(err_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      dup2(fd, 2);
      const int null = open("/dev/null", O_WRONLY);
      dup2(null, 1);
      std::vector<char*> argv;
      argv.push_back(const_cast<char*>(LEVGP_CLI_PATH));
      for (const std::string& a : args) argv.push_back(const_cast<char*>(a.c_str()));
      argv.push_back(nullptr);
      execv(LEVGP_CLI_PATH, argv.data());
      _exit(127);
    }
    return pid;
  }

  int Wait(pid_t pid) {
    int status = 0;
    waitpid(pid, &status, 0);
    return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  }

  int Run(const std::vector<std::string>& args, std::string* err) {
    const std::string err_path = dir_ + ".err";  // outside the directory that ListDir checks
    const int code = Wait(Start(args, err_path));
    *err = ReadText(err_path);
    std::remove(err_path.c_str());
    return code;
  }

  // Waits until the fit prints its first progress line (it is then inside the optimisers).
  void WaitForProgress(const std::string& err_path, double timeout_seconds) {
    const auto start = std::chrono::steady_clock::now();
    auto progressed = [&err_path] {
      const std::string text = ReadText(err_path);
      return text.find("levgp: stage") != std::string::npos ||
             text.find("levgp: robust step") != std::string::npos;
    };
    while (!progressed() &&
           std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count() <
               timeout_seconds) {
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
  }
};

// Issue 15: stop within seconds at sizes where one unpolled stretch used to take tens of them.
// The problems are sized so that the code before it either ran on for 9 s and then wrote its
// outputs anyway (fit), or died of the signal with exit 143 (predict, experiment); the bounds
// leave a wide margin for a loaded two-core machine.
class CliStop : public CliReliability {
 protected:
  // Waits until `needle` has appeared `count` times in the file, or the timeout passed.
  bool WaitFor(const std::string& path, const std::string& needle, int count, double timeout) {
    const auto start = std::chrono::steady_clock::now();
    for (;;) {
      const std::string text = ReadText(path);
      int seen = 0;
      for (size_t at = text.find(needle); at != std::string::npos; at = text.find(needle, at + 1))
        ++seen;
      if (seen >= count) return true;
      if (std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count() > timeout)
        return false;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
  }
  // Sends SIGTERM and returns the exit code; *seconds: from the signal to the exit.
  int Terminate(pid_t pid, double* seconds) {
    EXPECT_EQ(kill(pid, SIGTERM), 0);
    const auto sent = std::chrono::steady_clock::now();
    const int code = Wait(pid);
    *seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - sent).count();
    return code;
  }
  // What a started command did with a SIGTERM `after` the start: its exit code, the seconds from
  // the signal to the exit, and its stderr (whose file is removed).
  struct Stopped {
    int code = 0;
    double seconds = 0.0;
    std::string err;
  };
  Stopped TerminateAfter(pid_t pid, const std::string& err_path, std::chrono::milliseconds after) {
    std::this_thread::sleep_for(after);
    Stopped stopped;
    stopped.code = Terminate(pid, &stopped.seconds);
    stopped.err = ReadText(err_path);
    std::remove(err_path.c_str());
    return stopped;
  }
};

TEST_F(CliStop, SigtermInTheRobustStartsFinalPassesStopsAFit) {
  // A dense squared-exponential fit of 4,000 samples: its last concentration step (the third
  // progress line) is followed by two residual passes over all samples and two factorisations,
  // and before this change nothing polled after the first pass (3 s in): a signal there was
  // ignored and the model written (exit 0). Now every pass polls; what remains is one dense
  // LAPACK call of n = 4,000 (an inverse: 1-3 s, more on a loaded machine).
  const std::string data = Field("data.csv", 4000);
  const std::string err_path = dir_ + ".err";
  const pid_t pid = Start({"fit", "--data", data, "--inputs", "x1,x2", "--outputs", "y", "--kernel",
                           "se", "--model", Path("model.json"), "--report", Path("report.json")},
                          err_path);
  const bool reached = WaitFor(err_path, "levgp: robust step", 3, 90.0);
  std::this_thread::sleep_for(std::chrono::seconds(3));
  double seconds = 0.0;
  const int code = Terminate(pid, &seconds);
  const std::string err = ReadText(err_path);
  std::remove(err_path.c_str());
  ASSERT_TRUE(reached) << err;
  EXPECT_EQ(code, 130) << err;
  EXPECT_LT(seconds, 10.0) << err;
  EXPECT_NE(err.find("interrupted: no model or report written"), std::string::npos) << err;
  EXPECT_EQ(ListDir(), std::vector<std::string>{"data.csv"});
}

TEST_F(CliStop, SigtermDuringALargePredictLeavesNoOutput) {
  // A dense model of 3,000 samples and 100,000 test points with variances: a solve of 3,000 x 256
  // per batch of test points, a minute or more in all.
  const std::string data = Field("data.csv", 3000);
  std::string err;
  ASSERT_EQ(Run({"fit", "--data", data, "--inputs", "x1,x2", "--outputs", "y", "--kernel", "se",
                 "--hyper", "g2=1,l2=0.01,w2=0.0025", "--method", "none", "--model",
                 Path("model.json"), "--quiet"},
                &err),
            0)
      << err;
  {
    std::mt19937 engine(3);
    std::uniform_real_distribution<double> u(0.0, 1.0);
    std::ofstream test(Path("test.csv"));
    test << "x1,x2\n";
    for (int i = 0; i < 100000; ++i) test << u(engine) << "," << u(engine) << "\n";
  }
  const std::string err_path = dir_ + ".err";
  const pid_t pid = Start({"predict", "--model", Path("model.json"), "--data", Path("test.csv"),
                           "--out", Path("pred.csv")},
                          err_path);
  const Stopped stopped = TerminateAfter(pid, err_path, std::chrono::seconds(4));
  EXPECT_EQ(stopped.code, 130) << stopped.err;
  EXPECT_LT(stopped.seconds, 5.0) << stopped.err;
  EXPECT_NE(stopped.err.find("interrupted: no predictions written"), std::string::npos)
      << stopped.err;
  EXPECT_EQ(ListDir(), (std::vector<std::string>{"data.csv", "model.json", "test.csv"}));
}

TEST_F(CliStop, SigtermWhileAFitReadsItsDataLeavesNoOutput) {
  // 3 x 10^6 rows (about 80 MB): parsing them takes seconds, and until this change the handler
  // came only after them, so a signal then killed the fit (exit 143).
  const std::string data = Path("big.csv");
  {
    std::mt19937 engine(5);
    std::uniform_real_distribution<double> u(0.0, 1.0);
    std::FILE* file = std::fopen(data.c_str(), "w");
    ASSERT_NE(file, nullptr);
    std::fputs("x1,x2,y\n", file);
    for (int i = 0; i < 3000000; ++i)
      std::fprintf(file, "%.6f,%.6f,%.6f\n", u(engine), u(engine), u(engine));
    std::fclose(file);
  }
  const std::string err_path = dir_ + ".err";
  const pid_t pid =
      Start({"fit", "--data", data, "--inputs", "x1,x2", "--outputs", "y", "--kernel", "wendland",
             "--model", Path("model.json"), "--report", Path("report.json")},
            err_path);
  const Stopped stopped = TerminateAfter(pid, err_path, std::chrono::milliseconds(700));
  EXPECT_EQ(stopped.code, 130) << stopped.err;
  EXPECT_LT(stopped.seconds, 10.0) << stopped.err;
  EXPECT_NE(stopped.err.find("interrupted: no model or report written"), std::string::npos)
      << stopped.err;
  EXPECT_EQ(ListDir(), std::vector<std::string>{"big.csv"});
}

TEST_F(CliStop, SigtermDuringAnExperimentLeavesNoOutput) {
  // Two runs of the flip search on 3,000-sensor fields (dense squared exponential): each run
  // takes tens of seconds, and before this change the signal killed the process (exit 143).
  const std::string err_path = dir_ + ".err";
  const std::string out = Path("results");
  const pid_t pid =
      Start({"experiment", "field", "--runs", "2", "--n", "3000", "--methods", "RLfD-bin",
             "--outlier-rates", "0.2", "--kernel", "se", "--threads", "2", "--out", out},
            err_path);
  const Stopped stopped = TerminateAfter(pid, err_path, std::chrono::seconds(5));
  EXPECT_EQ(stopped.code, 130) << stopped.err;
  EXPECT_LT(stopped.seconds, 6.0) << stopped.err;
  EXPECT_NE(stopped.err.find("interrupted: no results written"), std::string::npos) << stopped.err;
  EXPECT_EQ(ListDir(), std::vector<std::string>{});  // not even the --out directory
}

TEST_F(CliReliability, SigintDuringFitLeavesNoOutputFiles) {
  const std::string data = Field("data.csv", 700);
  const std::string err_path = dir_ + ".err";
  const pid_t pid = Start({"fit", "--data", data, "--inputs", "x1,x2", "--outputs", "y", "--model",
                           Path("model.json"), "--report", Path("report.json")},
                          err_path);
  WaitForProgress(err_path, 30.0);
  std::this_thread::sleep_for(std::chrono::milliseconds(200));
  ASSERT_EQ(kill(pid, SIGINT), 0);
  const auto sent = std::chrono::steady_clock::now();
  const int code = Wait(pid);
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - sent).count();
  const std::string err = ReadText(err_path);
  std::remove(err_path.c_str());
  EXPECT_EQ(code, 130) << err;
  EXPECT_NE(err.find("interrupted: no model or report written"), std::string::npos) << err;
  EXPECT_LT(seconds, 20.0);  // stops at the next iteration, not at the end of the fit
  EXPECT_EQ(ListDir(), std::vector<std::string>{"data.csv"});  // no model, report or temp file
}

TEST_F(CliReliability, InterruptedFitLeavesACheckpointThatResumes) {
  const std::string data = Field("data.csv", 700);
  const std::string err_path = dir_ + ".err";
  // The plain start: hyperparameters on all samples (a checkpoint), then the flip search, whose
  // rounds are checkpointed too, so the signal finds work left to do.
  const std::vector<std::string> args = {"fit",
                                         "--data",
                                         data,
                                         "--inputs",
                                         "x1,x2",
                                         "--outputs",
                                         "y",
                                         "--model",
                                         Path("model.json"),
                                         "--checkpoint",
                                         Path("state.json"),
                                         "--checkpoint-interval",
                                         "0",
                                         "--hyper-start",
                                         "plain"};
  const pid_t pid = Start(args, err_path);
  // The first checkpoint is the robust start's result (its own steps are not checkpointed).
  const auto started = std::chrono::steady_clock::now();
  while (ReadText(Path("state.json")).empty() &&
         std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count() < 60.0)
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  ASSERT_EQ(kill(pid, SIGTERM), 0);
  const int code = Wait(pid);
  const std::string err = ReadText(err_path);
  std::remove(err_path.c_str());
  ASSERT_EQ(code, 130) << err;
  EXPECT_EQ(ListDir(), (std::vector<std::string>{"data.csv", "state.json"}));
  const nlohmann::json state = nlohmann::json::parse(ReadText(Path("state.json")));
  EXPECT_EQ(state["format"], "levgp-checkpoint");
  EXPECT_EQ(state["n"], 700);
  EXPECT_EQ(state["leverage"].size(), 700u);
}

TEST_F(CliStop, FitKilledInItsRobustStartResumesToTheUninterruptedResult) {
  // 700 samples: the robust start runs on all of them, and before this change it checkpointed
  // every concentration step; a fit resumed from one took those intermediate flags as final.
  const std::string data = Field("data.csv", 700);
  std::vector<std::string> args = {
      "fit",     "--data",           data,       "--inputs",         "x1,x2", "--outputs", "y",
      "--model", Path("model.json"), "--report", Path("report.json")};
  std::string err;
  ASSERT_EQ(Run(args, &err), 0) << err;
  const nlohmann::json uninterrupted = nlohmann::json::parse(ReadText(Path("report.json")));
  std::remove(Path("model.json").c_str());
  std::remove(Path("report.json").c_str());
  args.insert(args.end(), {"--checkpoint", Path("state.json"), "--checkpoint-interval", "0"});
  const std::string err_path = dir_ + ".err";
  const pid_t pid = Start(args, err_path);
  ASSERT_TRUE(WaitFor(err_path, "levgp: robust step", 2, 60.0)) << ReadText(err_path);
  double seconds = 0.0;
  const int code = Terminate(pid, &seconds);
  err = ReadText(err_path);
  std::remove(err_path.c_str());
  ASSERT_EQ(code, 130) << err;
  ASSERT_EQ(Run(args, &err), 0) << err;  // resumes from state.json when there is one
  const nlohmann::json resumed = nlohmann::json::parse(ReadText(Path("report.json")));
  EXPECT_EQ(resumed["leverage"], uninterrupted["leverage"]);
  EXPECT_EQ(resumed["hyper"], uninterrupted["hyper"]);
  EXPECT_EQ(resumed["log_marginal_likelihood"], uninterrupted["log_marginal_likelihood"]);
}

TEST_F(CliReliability, CheckpointOfACompletedFitResumesToTheSameModel) {
  const std::string data = Field("data.csv", 120);
  std::vector<std::string> args = {"fit",
                                   "--data",
                                   data,
                                   "--inputs",
                                   "x1,x2",
                                   "--outputs",
                                   "y",
                                   "--model",
                                   Path("model.json"),
                                   "--report",
                                   Path("report.json"),
                                   "--checkpoint",
                                   Path("state.json"),
                                   "--quiet"};
  std::string err;
  ASSERT_EQ(Run(args, &err), 0) << err;
  const nlohmann::json first = nlohmann::json::parse(ReadText(Path("report.json")));
  ASSERT_EQ(Run(args, &err), 0) << err;  // the checkpoint exists now: resumed from it
  const nlohmann::json second = nlohmann::json::parse(ReadText(Path("report.json")));
  EXPECT_EQ(first["leverage"], second["leverage"]);
  // Resuming on other data is refused, naming the file.
  const std::string other = Field("other.csv", 120, 2);
  args[2] = other;
  EXPECT_EQ(Run(args, &err), 2);
  EXPECT_NE(err.find("belongs to other data"), std::string::npos) << err;
  // A corrupt checkpoint is refused with its place.
  std::ofstream(Path("bad.json")) << "{\"format\": \"levgp-checkpoint\", \"format_version\": 1,";
  args[2] = data;
  args.push_back("--resume");
  args.push_back(Path("bad.json"));
  EXPECT_EQ(Run(args, &err), 2);
  EXPECT_NE(err.find("bad.json: corrupt or truncated JSON"), std::string::npos) << err;
}

TEST_F(CliReliability, MaxMemoryRefusesWithTheEstimate) {
  const std::string data = Field("data.csv", 300);
  std::string err;
  EXPECT_EQ(Run({"fit", "--data", data, "--inputs", "x1,x2", "--outputs", "y", "--model",
                 Path("model.json"), "--max-memory", "1M"},
                &err),
            1);
  EXPECT_NE(err.find("needs an estimated"), std::string::npos) << err;
  EXPECT_NE(err.find("1.00 MiB"), std::string::npos) << err;
  EXPECT_EQ(Run({"evaluate", "--data", data, "--inputs", "x1,x2", "--outputs", "y", "--hyper",
                 "g2=1,l2=0.01,w2=0.01", "--report", Path("r.json"), "--max-memory", "100K"},
                &err),
            1);
  EXPECT_NE(err.find("needs an estimated"), std::string::npos) << err;
  for (const char* bad : {"-1G", "2X", "G", "nan", "1e999"}) {
    EXPECT_EQ(Run({"fit", "--data", data, "--inputs", "x1,x2", "--outputs", "y", "--model",
                   Path("model.json"), "--max-memory", bad},
                  &err),
              2)
        << bad;
    EXPECT_NE(err.find("--max-memory: bad value"), std::string::npos) << err;
  }
  EXPECT_EQ(Run({"evaluate", "--data", data, "--inputs", "x1,x2", "--outputs", "y", "--hyper",
                 "g2=1,l2=0.01,w2=0.01", "--report", Path("r.json"), "--max-memory", "unlimited"},
                &err),
            0)
      << err;
  EXPECT_EQ(ListDir(), (std::vector<std::string>{"data.csv", "r.json"}));
}

TEST_F(CliReliability, AllocationFailureBelowTheEstimateFailsWithAMessage) {
  // A dense fit of 5,000 samples needs an estimated 763 MiB (4 n^2 doubles); with --max-memory
  // unlimited and the address space limited to 700 MiB (ulimit -v) an allocation fails inside the
  // likelihood: exit 1 with a message, not a crash (a signal would give 128 + its number).
  const std::string data = Field("data.csv", 5000);
  const std::string err_path = dir_ + ".err";
  const pid_t pid = Start({"fit", "--data", data, "--inputs", "x1,x2", "--outputs", "y", "--kernel",
                           "se", "--hyper", "g2=1,l2=0.01,w2=0.0025", "--method", "none", "--model",
                           Path("model.json"), "--max-memory", "unlimited", "--quiet"},
                          err_path, rlim_t{700} << 20);
  const int code = Wait(pid);
  const std::string err = ReadText(err_path);
  std::remove(err_path.c_str());
  EXPECT_EQ(code, 1) << err;
  EXPECT_NE(err.find("levgp: error: fit failed: out of memory"), std::string::npos) << err;
  EXPECT_EQ(ListDir(), std::vector<std::string>{"data.csv"});
}

TEST_F(CliReliability, JitterIsReported) {
  // Every row twice and w2 tiny: K is singular to working precision.
  std::ostringstream text;
  text << "x,y\n";
  for (int i = 0; i < 30; ++i) text << i / 30.0 << "," << std::sin(i / 5.0) << "\n";
  for (int i = 0; i < 30; ++i) text << i / 30.0 << "," << std::sin(i / 5.0) << "\n";
  std::ofstream(Path("dup.csv")) << text.str();
  std::string err;
  ASSERT_EQ(Run({"evaluate", "--data", Path("dup.csv"), "--inputs", "x", "--outputs", "y",
                 "--hyper", "g2=1,l2=0.05,w2=1e-300", "--report", Path("r.json")},
                &err),
            0)
      << err;
  EXPECT_NE(err.find("jitter"), std::string::npos) << err;
  const nlohmann::json report = nlohmann::json::parse(ReadText(Path("r.json")));
  EXPECT_GT(report["jitter"].get<double>(), 0.0);
}

}  // namespace
}  // namespace levgp
