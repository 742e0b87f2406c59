// libFuzzer target: the --hyper spec parser of the CLI (ApplyHyperSpec, src/cli/common.cc). The
// first byte picks the kernel (se or wendland), ARD (0-3 input scales) and require_all; the rest is
// the spec. An accepted spec must give a valid kernel; a refused one must say "--hyper: ".
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>
#include <vector>

#include "cli/commands.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size == 0) return 0;
  const uint8_t mode = data[0];
  const std::string spec(reinterpret_cast<const char*>(data + 1), size - 1);
  levgp::Kernel kernel = (mode & 1) ? levgp::Kernel::Wendland(1.0, 1.0, 0.01)
                                    : levgp::Kernel::SquaredExponential(1.0, 1.0, 0.01);
  const int scales = (mode >> 1) & 3;
  if (scales > 0) kernel.set_input_scales(std::vector<double>(scales, 1.0));
  const bool require_all = (mode >> 3) & 1;
  std::string error;
  if (levgp::cli::ApplyHyperSpec(spec, require_all, &kernel, &error)) {
    if (!kernel.IsValid(scales > 0 ? scales : 1, &error)) std::abort();
  } else if (error.rfind("--hyper: ", 0) != 0) {
    std::abort();
  }
  return 0;
}
