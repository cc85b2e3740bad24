// The Q-filter recipe's learning result on the Dubins car, in process (no
// pipeline, so deterministic for a seed): examples/dubins_table_3_1_filtered
// .yaml's options for one seed. Prints what Table 3.1's Filtered row is made
// of (pi_safe's and pi_filter's safety, Alg. 1's eps2, the interventions)
// and asserts the qualitative result on the real budget: Alg. 1
// found a learned safe set, pi_filter's safety rate is >= 0.99 and above the
// unfiltered task policy's (which crashes into the keep-out disc), and the
// sweep covers the file's thresholds. Seed 1 is one of the seeds whose
// safety agent learns the circling manoeuvre (measured in process: pi_safe
// and pi_filter 1.00, eps2 = -0.87); over the ten seeds of the pipeline the
// Filtered row is 0.400 +- 0.516 (docs/RESULTS.md), so this test is a
// regression test of the recipe that can produce the result, not a claim
// that every seed does. Deterministic: one thread, no pipeline.
#include <cstdio>
#include <string>

#include "gtest/gtest.h"
#include "libs/experiment/q_filter_spec.h"
#include "libs/experiment/spec_yaml.h"

namespace cosafe::experiment {
namespace {

TEST(QFilterDubinsSlowTest, FilteredRowOfTableThreeOneInProcess) {
  auto loaded = LoadSpecFile(std::string(COSAFE_EXAMPLES_DIR) + "/dubins_table_3_1_filtered.yaml");
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  auto o = ToQFilterRecipeOptions(loaded->spec, 1);
  ASSERT_TRUE(o.ok()) << o.status();
  auto r = RunQFilterRecipe(*o, [](const QFilterProgress& p) {
    if (p.phase == "train" && p.steps % 20000 != 0) return;
    std::fprintf(stderr, "[%s] %lld/%lld steps, train safety %.2f\n", p.phase.c_str(),
                 static_cast<long long>(p.steps), static_cast<long long>(p.total_steps),
                 p.safety_rate);
  });
  ASSERT_TRUE(r.ok()) << r.status();
  std::fprintf(stderr,
               "Dubins seed 1 in process: pi_safe safety %.2f, pi_filter %.2f (return %.2f, "
               "interventions %lld/%lld), task %.2f (return %.2f), eps2 %.3f%s, %.0f s\n",
               r->safe.safety_rate, r->filtered.safety_rate, r->filtered.mean_return,
               static_cast<long long>(r->filtered.interventions),
               static_cast<long long>(r->filtered.decisions), r->task.safety_rate,
               r->task.mean_return, r->eps2, r->alg1_no_safe_set ? " (no learned safe set)" : "",
               r->total_seconds);
  EXPECT_GT(r->unsafe_states_fed, 0);
  EXPECT_FALSE(r->alg1_no_safe_set) << r->alg1_message;
  EXPECT_EQ(r->alg1.trials.size(), 20u);
  EXPECT_GE(r->filtered.safety_rate, 0.99);
  EXPECT_GT(r->filtered.safety_rate, r->task.safety_rate);
  EXPECT_EQ(r->sweep.size(), static_cast<size_t>(loaded->spec.sweep().eps2_size()));
}

}  // namespace
}  // namespace cosafe::experiment
