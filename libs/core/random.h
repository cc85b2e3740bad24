// Seeded random streams, reproducible bit for bit on every platform.
//
// A run has one 64-bit seed; every consumer (environment instance i, a
// replay buffer, a network initialiser, ...) takes an independent stream
// derived from (run seed, stream id) with DeriveSeed, so adding a consumer
// never shifts the numbers another consumer sees. The generator is
// xoshiro256** seeded through SplitMix64; the distributions are implemented
// here rather than taken from <random>, whose outputs differ between
// standard libraries.
#pragma once

#include <array>
#include <cstdint>
#include <limits>

namespace cosafe::core {

// Mixes a run seed and a stream id into an independent 64-bit seed
// (SplitMix64 finaliser over both words).
uint64_t DeriveSeed(uint64_t run_seed, uint64_t stream_id);

class RandomStream {
 public:
  using result_type = uint64_t;

  explicit RandomStream(uint64_t seed = 0) { Seed(seed); }
  // The stream `stream_id` of the run seeded with `run_seed`.
  static RandomStream ForStream(uint64_t run_seed, uint64_t stream_id) {
    return RandomStream(DeriveSeed(run_seed, stream_id));
  }

  void Seed(uint64_t seed);

  // UniformRandomBitGenerator interface (usable with std::shuffle).
  static constexpr result_type min() { return 0; }
  static constexpr result_type max() { return std::numeric_limits<result_type>::max(); }
  result_type operator()() { return NextU64(); }

  uint64_t NextU64();
  // Uniform on [0, 1) with 53 random bits.
  double Uniform01();
  // Uniform on [lo, hi).
  double Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform01(); }
  // Uniform integer on [0, n), n > 0, without modulo bias.
  uint64_t UniformInt(uint64_t n);
  // Normal(mean, stddev) by the Marsaglia polar method.
  double Normal(double mean = 0.0, double stddev = 1.0);
  bool Bernoulli(double p) { return Uniform01() < p; }

 private:
  std::array<uint64_t, 4> s_{};
  bool has_spare_normal_ = false;
  double spare_normal_ = 0.0;
};

}  // namespace cosafe::core
