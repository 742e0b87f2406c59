// The Rademacher probes of the stochastic gradient (Hutchinson), drawn by a counter-based
// generator: any process can draw the signs of any sample without drawing those before it, so that
// the ranks of the MUMPS path build their own rows of the probes and get exactly the one-process
// probes.
#ifndef LEVGP_SRC_LINALG_PROBE_SIGNS_H_
#define LEVGP_SRC_LINALG_PROBE_SIGNS_H_

#include <cstdint>

namespace levgp {
namespace internal {

// SplitMix64's finaliser: a bijection of 64-bit words whose outputs pass BigCrush as a stream.
inline std::uint64_t MixBits(std::uint64_t x) {
  x += 0x9E3779B97F4A7C15ULL;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ULL;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBULL;
  return x ^ (x >> 31);
}

/// The 64 signs of `probe` at samples 64 w, ..., 64 w + 63 of evaluation `evaluation` (bit b set:
/// +1 at sample 64 w + b).
inline std::uint64_t ProbeSignWord(std::uint64_t seed, int evaluation, int probe, int w) {
  const std::uint64_t stream = MixBits(MixBits(seed) ^ static_cast<std::uint64_t>(evaluation));
  return MixBits(stream ^
                 ((static_cast<std::uint64_t>(probe) << 32) | static_cast<std::uint32_t>(w)));
}

/// +1 or -1: sample `sample`'s entry of probe `probe` in evaluation `evaluation`.
inline double ProbeSign(std::uint64_t seed, int evaluation, int probe, int sample) {
  return (ProbeSignWord(seed, evaluation, probe, sample >> 6) >> (sample & 63)) & 1ULL ? 1.0 : -1.0;
}

/// +1 or -1: sample `sample`'s sign in the probes of diag(K^-1) (likelihood/probed_diagonal.h),
/// a stream of its own, drawn on one process or on the ranks alike.
inline double RowSign(std::uint64_t seed, int sample) {
  const std::uint64_t word =
      MixBits(MixBits(seed ^ 0xD1B54A32D192ED03ULL) ^ static_cast<std::uint32_t>(sample >> 6));
  return (word >> (sample & 63)) & 1ULL ? 1.0 : -1.0;
}

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_SRC_LINALG_PROBE_SIGNS_H_
