// levgp fit --plot: the picture is drawn by the levgp Python package (levgp/plotting.py), so that
// the command line and levgp.plot_fit draw exactly the same figure from one implementation.
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "commands.h"

// Set by CMake: the interpreter the build found (Debian's /usr/bin/python3 when present) and the
// Python install directory relative to the installed binary's directory.
#ifndef LEVGP_CLI_PYTHON
#define LEVGP_CLI_PYTHON "python3"
#endif
#ifndef LEVGP_CLI_PYTHON_DIR_FROM_BIN
#define LEVGP_CLI_PYTHON_DIR_FROM_BIN "../lib/python3/dist-packages"
#endif

namespace levgp {
namespace cli {
namespace {

bool IsFile(const std::string& path) {
  struct stat info {};
  return ::stat(path.c_str(), &info) == 0 && S_ISREG(info.st_mode);
}

std::string ExecutableDirectory() {
  std::vector<char> buffer(4096);
  const ssize_t length = ::readlink("/proc/self/exe", buffer.data(), buffer.size() - 1);
  if (length <= 0) return ".";
  const std::string path(buffer.data(), static_cast<size_t>(length));
  const size_t slash = path.rfind('/');
  return slash == std::string::npos ? "." : path.substr(0, slash);
}

// Runs argv (argv[0] looked up on PATH) with `python_path` in front of PYTHONPATH and the Agg
// backend (no display is needed). Returns the exit code, 127 if it could not be started.
int Run(const std::vector<std::string>& argv, const std::string& python_path) {
  const pid_t child = ::fork();
  if (child < 0) return 127;
  if (child == 0) {
    const char* old_path = std::getenv("PYTHONPATH");
    const std::string path = old_path && *old_path ? python_path + ":" + old_path : python_path;
    ::setenv("PYTHONPATH", path.c_str(), 1);
    ::setenv("MPLBACKEND", "Agg", 1);
    std::vector<char*> args;
    for (const std::string& a : argv) args.push_back(const_cast<char*>(a.c_str()));
    args.push_back(nullptr);
    ::execvp(args[0], args.data());
    _exit(127);  // exec failed: no interpreter of that name
  }
  int status = 0;
  while (::waitpid(child, &status, 0) < 0) {
    if (errno != EINTR) return 127;
  }
  return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
}

}  // namespace

bool FindPlotter(Plotter* plotter, std::string* error) {
  const char* python = std::getenv("LEVGP_PYTHON");
  plotter->python = python && *python ? python : LEVGP_CLI_PYTHON;
  // The build tree keeps the package in <build>/python next to <build>/levgp; an installed binary
  // finds it in the prefix's Python directory.
  const std::string bin = ExecutableDirectory();
  const std::vector<std::string> candidates = {bin + "/python",
                                               bin + "/" + LEVGP_CLI_PYTHON_DIR_FROM_BIN};
  plotter->python_path.clear();
  for (const std::string& dir : candidates) {
    if (IsFile(dir + "/levgp/plotting.py") && IsFile(dir + "/levgp/__init__.py")) {
      plotter->python_path = dir;
      break;
    }
  }
  if (plotter->python_path.empty()) {
    *error = "--plot needs the levgp Python package (levgp/plotting.py), looked for in " +
             candidates[0] + " and " + candidates[1] +
             " (build with pybind11, or install the package with `cmake --install`)";
    return false;
  }
  // Checked before the fit, so that a missing matplotlib does not cost a whole fit.
  const int code = Run({plotter->python, "-m", "levgp.plotting", "--check"}, plotter->python_path);
  if (code == 127) {
    *error = "--plot needs a Python interpreter: '" + plotter->python +
             "' could not be run (set LEVGP_PYTHON to one with numpy and matplotlib)";
    return false;
  }
  if (code != 0) {
    *error = "--plot: '" + plotter->python + " -m levgp.plotting --check' failed (exit " +
             std::to_string(code) +
             "; see above: numpy and matplotlib are needed, e.g. Debian's "
             "python3-matplotlib)";
    return false;
  }
  return true;
}

bool RunPlotter(const Plotter& plotter, const std::vector<std::string>& args, std::string* error) {
  std::vector<std::string> argv = {plotter.python, "-m", "levgp.plotting"};
  argv.insert(argv.end(), args.begin(), args.end());
  const int code = Run(argv, plotter.python_path);
  if (code != 0) {
    *error = "--plot: the plot script failed (exit " + std::to_string(code) + ")";
    return false;
  }
  return true;
}

}  // namespace cli
}  // namespace levgp
