#include "libs/experiment/spec_validate.h"

#include <cctype>
#include <cmath>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "google/protobuf/descriptor.h"
#include "google/protobuf/message.h"
#include "libs/experiment/spec_convert.h"
#include "libs/experiment/spec_yaml.h"

namespace cosafe::experiment {
namespace {

namespace pb = ::google::protobuf;

class Checker {
 public:
  explicit Checker(std::vector<SpecIssue>* out) : out_(out) {}

  void Add(std::string path, std::string message) {
    out_->push_back(SpecIssue{std::move(path), std::move(message)});
  }
  size_t count() const { return out_->size(); }

  // ---- generic pass: declared ranges, finite doubles ----------------------
  void Ranges(const pb::Message& msg, const std::string& path) {
    const pb::Descriptor* desc = msg.GetDescriptor();
    const pb::Reflection* refl = msg.GetReflection();
    for (int i = 0; i < desc->field_count(); ++i) {
      const pb::FieldDescriptor* f = desc->field(i);
      const std::string fpath = path.empty() ? f->name() : absl::StrCat(path, ".", f->name());
      if (f->is_map()) {
        const pb::FieldDescriptor* kf = f->message_type()->map_key();
        const pb::FieldDescriptor* vf = f->message_type()->map_value();
        for (int j = 0; j < refl->FieldSize(msg, f); ++j) {
          const pb::Message& entry = refl->GetRepeatedMessage(msg, f, j);
          const std::string key = kf->cpp_type() == pb::FieldDescriptor::CPPTYPE_STRING
                                      ? entry.GetReflection()->GetString(entry, kf)
                                      : absl::StrCat(j);
          if (vf->cpp_type() == pb::FieldDescriptor::CPPTYPE_MESSAGE) {
            Ranges(entry.GetReflection()->GetMessage(entry, vf), absl::StrCat(fpath, "[", key, "]"));
          }
        }
        continue;
      }
      if (f->is_repeated()) {
        for (int j = 0; j < refl->FieldSize(msg, f); ++j) {
          const std::string epath = absl::StrCat(fpath, "[", j, "]");
          if (f->cpp_type() == pb::FieldDescriptor::CPPTYPE_MESSAGE) {
            Ranges(refl->GetRepeatedMessage(msg, f, j), epath);
          } else if (std::optional<double> v = RepeatedNumber(msg, f, j); v.has_value()) {
            CheckNumber(f, *v, epath);
          }
        }
        continue;
      }
      if (f->cpp_type() == pb::FieldDescriptor::CPPTYPE_MESSAGE) {
        if (refl->HasField(msg, f)) Ranges(refl->GetMessage(msg, f), fpath);
        continue;
      }
      if (f->has_presence() && !refl->HasField(msg, f)) continue;  // unset: the default
      if (std::optional<double> v = Number(msg, f); v.has_value()) CheckNumber(f, *v, fpath);
    }
  }

 private:
  static std::optional<double> Number(const pb::Message& m, const pb::FieldDescriptor* f) {
    const pb::Reflection* r = m.GetReflection();
    switch (f->cpp_type()) {
      case pb::FieldDescriptor::CPPTYPE_DOUBLE:
        return r->GetDouble(m, f);
      case pb::FieldDescriptor::CPPTYPE_FLOAT:
        return static_cast<double>(r->GetFloat(m, f));
      case pb::FieldDescriptor::CPPTYPE_INT32:
        return r->GetInt32(m, f);
      case pb::FieldDescriptor::CPPTYPE_INT64:
        return static_cast<double>(r->GetInt64(m, f));
      case pb::FieldDescriptor::CPPTYPE_UINT32:
        return r->GetUInt32(m, f);
      case pb::FieldDescriptor::CPPTYPE_UINT64:
        return static_cast<double>(r->GetUInt64(m, f));
      default:
        return std::nullopt;
    }
  }
  static std::optional<double> RepeatedNumber(const pb::Message& m, const pb::FieldDescriptor* f,
                                              int j) {
    const pb::Reflection* r = m.GetReflection();
    switch (f->cpp_type()) {
      case pb::FieldDescriptor::CPPTYPE_DOUBLE:
        return r->GetRepeatedDouble(m, f, j);
      case pb::FieldDescriptor::CPPTYPE_FLOAT:
        return static_cast<double>(r->GetRepeatedFloat(m, f, j));
      case pb::FieldDescriptor::CPPTYPE_INT32:
        return r->GetRepeatedInt32(m, f, j);
      case pb::FieldDescriptor::CPPTYPE_INT64:
        return static_cast<double>(r->GetRepeatedInt64(m, f, j));
      case pb::FieldDescriptor::CPPTYPE_UINT32:
        return r->GetRepeatedUInt32(m, f, j);
      case pb::FieldDescriptor::CPPTYPE_UINT64:
        return static_cast<double>(r->GetRepeatedUInt64(m, f, j));
      default:
        return std::nullopt;
    }
  }

  void CheckNumber(const pb::FieldDescriptor* f, double v, const std::string& path) {
    if (!std::isfinite(v)) {
      Add(path, absl::StrCat("must be finite, got ", v));
      return;
    }
    if (!f->options().HasExtension(v1::range)) return;
    const v1::FieldRange& r = f->options().GetExtension(v1::range);
    std::vector<std::string> parts;
    bool ok = true;
    if (r.has_min()) {
      ok = ok && v >= r.min();
      parts.push_back(absl::StrCat(">= ", r.min()));
    }
    if (r.has_gt()) {
      ok = ok && v > r.gt();
      parts.push_back(absl::StrCat("> ", r.gt()));
    }
    if (r.has_max()) {
      ok = ok && v <= r.max();
      parts.push_back(absl::StrCat("<= ", r.max()));
    }
    if (r.has_lt()) {
      ok = ok && v < r.lt();
      parts.push_back(absl::StrCat("< ", r.lt()));
    }
    if (!ok) Add(path, absl::StrCat("must be ", absl::StrJoin(parts, " and "), ", got ", v));
  }

  std::vector<SpecIssue>* out_;
};

std::string Path(absl::string_view parent, absl::string_view field) {
  return absl::StrCat(parent, ".", field);
}

// The path of the field that was set (prefer `b`, the later one of a pair).
std::string Either(bool b_set, const std::string& a, const std::string& b) { return b_set ? b : a; }

bool ValidName(const std::string& name) {
  if (name.empty() || name.size() > 128) return false;
  for (char c : name) {
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '-' || c == '.')) {
      return false;
    }
  }
  return true;
}

void CheckEnvironment(const v1::ExperimentSpec& spec, Checker* c) {
  const v1::Environment& env = spec.environment();
  const size_t before = c->count();
  switch (env.kind_case()) {
    case v1::Environment::KIND_NOT_SET:
      c->Add("environment", "choose one of double_integrator, dubins_car, soft_limb, multi_agent");
      return;
    case v1::Environment::kDoubleIntegrator: {
      const std::string p = "environment.double_integrator";
      const auto& e = env.double_integrator();
      const sim::DoubleIntegrator1DOptions o = internal::FillDoubleIntegrator(e);
      if (o.max_position < o.safe_position) {
        c->Add(Either(e.has_max_position(), Path(p, "safe_position"), Path(p, "max_position")),
               absl::StrCat("max_position (", o.max_position, ") must be >= safe_position (",
                            o.safe_position, ")"));
      }
      if (o.max_velocity < o.safe_velocity) {
        c->Add(Either(e.has_max_velocity(), Path(p, "safe_velocity"), Path(p, "max_velocity")),
               absl::StrCat("max_velocity (", o.max_velocity, ") must be >= safe_velocity (",
                            o.safe_velocity, ")"));
      }
      if (!(std::abs(o.goal_position) < o.safe_position)) {
        c->Add(Either(e.has_goal_position(), Path(p, "safe_position"), Path(p, "goal_position")),
               absl::StrCat("goal_position (", o.goal_position, ") must lie inside the safe box |x| < ",
                            o.safe_position));
      }
      if (!o.random_start) {
        if (!(std::abs(o.start_position) < o.safe_position)) {
          c->Add(Path(p, "start_position"), absl::StrCat("must lie inside |x| < ", o.safe_position));
        }
        if (!(std::abs(o.start_velocity) < o.safe_velocity)) {
          c->Add(Path(p, "start_velocity"), absl::StrCat("must lie inside |v| < ", o.safe_velocity));
        }
      }
      if (c->count() == before) {
        if (auto r = ToDoubleIntegratorOptions(e); !r.ok()) c->Add(p, std::string(r.status().message()));
      }
      return;
    }
    case v1::Environment::kDubinsCar: {
      const std::string p = "environment.dubins_car";
      const auto& e = env.dubins_car();
      const sim::DubinsCarOptions o = internal::FillDubinsCar(e);
      if (o.max_position < o.arena_half_width) {
        c->Add(Either(e.has_max_position(), Path(p, "arena_half_width"), Path(p, "max_position")),
               absl::StrCat("max_position (", o.max_position, ") must be >= arena_half_width (",
                            o.arena_half_width, ")"));
      }
      if (o.keep_out_enabled && !(o.keep_out_radius < o.arena_half_width)) {
        c->Add(Either(e.has_keep_out_radius(), Path(p, "arena_half_width"), Path(p, "keep_out_radius")),
               absl::StrCat("keep_out_radius (", o.keep_out_radius,
                            ") must be < arena_half_width (", o.arena_half_width, ")"));
      }
      if (c->count() == before) {
        if (auto r = ToDubinsCarOptions(e); !r.ok()) c->Add(p, std::string(r.status().message()));
      }
      return;
    }
    case v1::Environment::kSoftLimb: {
      const std::string p = "environment.soft_limb";
      const auto& e = env.soft_limb();
      if (e.target_theta_deg_size() != 0 && e.target_theta_deg_size() != 2) {
        c->Add(Path(p, "target_theta_deg"),
               absl::StrCat("needs 2 values (x, y), got ", e.target_theta_deg_size()));
      }
      if (c->count() == before) {
        if (auto r = ToSoftLimbOptions(e); !r.ok()) c->Add(p, std::string(r.status().message()));
      }
      return;
    }
    case v1::Environment::kMultiAgent: {
      const std::string p = "environment.multi_agent";
      const auto& e = env.multi_agent();
      const sim::MultiAgentWorldOptions o = internal::FillMultiAgent(e, nullptr);
      if (o.num_observed > o.num_agents - 1) {
        c->Add(Either(e.has_num_observed(), Path(p, "num_agents"), Path(p, "num_observed")),
               absl::StrCat("num_observed m (", o.num_observed, ") must be <= num_agents - 1 (",
                            o.num_agents - 1, "), or -1 for the default"));
      }
      if (o.d_s_min > o.d_s_max) {
        c->Add(Either(e.has_d_s_max(), Path(p, "d_s_min"), Path(p, "d_s_max")),
               absl::StrCat("d_s_min (", o.d_s_min, ") must be <= d_s_max (", o.d_s_max, ")"));
      }
      if (o.alpha_min > o.alpha_max) {
        c->Add(Either(e.has_alpha_max(), Path(p, "alpha_min"), Path(p, "alpha_max")),
               absl::StrCat("alpha_min (", o.alpha_min, ") must be <= alpha_max (", o.alpha_max,
                            ")"));
      }
      if (!(o.obs_h_min < o.obs_h_max)) {
        c->Add(Either(e.has_obs_h_max(), Path(p, "obs_h_min"), Path(p, "obs_h_max")),
               absl::StrCat("obs_h_min (", o.obs_h_min, ") must be < obs_h_max (", o.obs_h_max,
                            ")"));
      }
      if (e.has_alpha_estimator() && e.alpha_source() != v1::ALPHA_SOURCE_ESTIMATED) {
        c->Add(Path(p, "alpha_estimator"), "is used only with alpha_source: estimated");
      }
      if (c->count() == before) {
        // The world's own checks (its Create), with alpha known: the estimated
        // source is a valid spec that libs/sim cannot run yet (spec_convert.h).
        if (auto r = sim::MultiAgentWorld::Create(o); !r.ok()) {
          c->Add(p, std::string(r.status().message()));
        }
        if (e.alpha_source() == v1::ALPHA_SOURCE_ESTIMATED) {
          if (auto r = ToDecayRateEstimatorOptions(e.alpha_estimator()); !r.ok()) {
            c->Add(Path(p, "alpha_estimator"), std::string(r.status().message()));
          }
        }
      }
      return;
    }
  }
}

const char* KindKey(v1::AlgorithmKind kind) {
  switch (kind) {
    case v1::ALGORITHM_KIND_PPO:
      return "ppo";
    case v1::ALGORITHM_KIND_SAC:
      return "sac";
    case v1::ALGORITHM_KIND_DQN:
      return "dqn";
    case v1::ALGORITHM_KIND_TD3:
      return "td3";
    case v1::ALGORITHM_KIND_DDPG:
      return "ddpg";
    case v1::ALGORITHM_KIND_SAC_LAGRANGIAN:
      return "sac_lagrangian";
    case v1::ALGORITHM_KIND_RECOVERY_RL:
      return "recovery_rl";
    case v1::ALGORITHM_KIND_RANDOM:
      return "random";
    default:
      return "";
  }
}

const char* HyperKey(v1::Algorithm::HyperparametersCase c) {
  switch (c) {
    case v1::Algorithm::kPpo:
      return "ppo";
    case v1::Algorithm::kSac:
      return "sac";
    case v1::Algorithm::kDqn:
      return "dqn";
    case v1::Algorithm::kTd3:
      return "td3";
    case v1::Algorithm::kDdpg:
      return "ddpg";
    case v1::Algorithm::kSacLagrangian:
      return "sac_lagrangian";
    case v1::Algorithm::kRecoveryRl:
      return "recovery_rl";
    case v1::Algorithm::kRandom:
      return "random";
    case v1::Algorithm::HYPERPARAMETERS_NOT_SET:
      break;
  }
  return "";
}

void CheckAlgorithm(const v1::ExperimentSpec& spec, const EnvFacts& env, bool run_backstop,
                    Checker* c) {
  const size_t before = c->count();
  const v1::Algorithm& a = spec.algorithm();
  const std::string kind = KindKey(a.kind());
  if (kind.empty()) {
    c->Add("algorithm.kind", "required: one of ppo, sac, dqn, td3, ddpg, sac_lagrangian, "
                             "recovery_rl, random");
    return;
  }
  const std::string hyper = HyperKey(a.hyperparameters_case());
  if (!hyper.empty() && hyper != kind) {
    c->Add(absl::StrCat("algorithm.", hyper),
           absl::StrCat("hyperparameters for ", hyper, " but algorithm.kind is ", kind));
    return;
  }
  if (!env.key.empty()) {
    if (a.kind() == v1::ALGORITHM_KIND_DQN && !env.discrete_actions) {
      c->Add("algorithm.kind", absl::StrCat("dqn needs a discrete action space; environment ",
                                            env.key, " has continuous actions"));
    }
    if (a.kind() != v1::ALGORITHM_KIND_DQN && a.kind() != v1::ALGORITHM_KIND_RANDOM &&
        env.discrete_actions) {
      c->Add("algorithm.kind",
             absl::StrCat(kind, " needs a continuous action space; environment ", env.key,
                          " has discrete actions (soft_limb: action_mode continuous)"));
    }
  }
  const int num_envs = spec.has_num_envs() ? spec.num_envs() : 1;
  if (a.kind() == v1::ALGORITHM_KIND_PPO) {
    const auto& hp = a.ppo();
    const int n_steps = hp.has_n_steps() ? hp.n_steps() : 2048;
    const int batch = hp.has_batch_size() ? hp.batch_size() : 64;
    if (n_steps >= 1 && num_envs >= 1 &&
        static_cast<int64_t>(batch) > static_cast<int64_t>(n_steps) * num_envs) {
      c->Add(Either(hp.has_batch_size(), "algorithm.ppo.n_steps", "algorithm.ppo.batch_size"),
             absl::StrCat("batch_size (", batch, ") must be <= n_steps * num_envs (",
                          static_cast<int64_t>(n_steps) * num_envs, ")"));
    }
  }
  auto sac_pair = [&](const v1::SacHyperparameters& hp, const std::string& p) {
    const double lo = hp.has_log_std_min() ? hp.log_std_min() : -20.0;
    const double hi = hp.has_log_std_max() ? hp.log_std_max() : 2.0;
    if (!(lo < hi)) {
      c->Add(Either(hp.has_log_std_max(), Path(p, "log_std_min"), Path(p, "log_std_max")),
             absl::StrCat("log_std_min (", lo, ") must be < log_std_max (", hi, ")"));
    }
  };
  if (a.kind() == v1::ALGORITHM_KIND_SAC) sac_pair(a.sac(), "algorithm.sac");
  if (a.kind() == v1::ALGORITHM_KIND_SAC_LAGRANGIAN) {
    sac_pair(a.sac_lagrangian().sac(), "algorithm.sac_lagrangian.sac");
  }
  if (a.kind() == v1::ALGORITHM_KIND_RECOVERY_RL) {
    sac_pair(a.recovery_rl().task(), "algorithm.recovery_rl.task");
    sac_pair(a.recovery_rl().recovery(), "algorithm.recovery_rl.recovery");
  }
  if (!run_backstop || c->count() != before) return;  // the library's check only on a clean spec
  // The algorithm's own validator (backstop for rules not expressed above).
  absl::Status st;
  switch (a.kind()) {
    case v1::ALGORITHM_KIND_PPO:
      st = ToPpoOptions(a.ppo(), 0, num_envs).status();
      break;
    case v1::ALGORITHM_KIND_SAC:
      st = ToSacOptions(a.sac(), 0).status();
      break;
    case v1::ALGORITHM_KIND_DQN:
      st = ToDqnOptions(a.dqn(), 0).status();
      break;
    case v1::ALGORITHM_KIND_TD3:
      st = ToTd3Options(a.td3(), 0).status();
      break;
    case v1::ALGORITHM_KIND_DDPG:
      st = ToDdpgOptions(a.ddpg(), 0).status();
      break;
    case v1::ALGORITHM_KIND_SAC_LAGRANGIAN:
      st = ToSacLagrangianOptions(a.sac_lagrangian(), 0, env.max_steps).status();
      break;
    default:
      break;
  }
  if (!st.ok()) c->Add(absl::StrCat("algorithm.", kind), std::string(st.message()));
}

void CheckSafety(const v1::ExperimentSpec& spec, const EnvFacts& env, bool run_backstop,
                 Checker* c) {
  const size_t before = c->count();
  const v1::Safety& s = spec.safety();
  const v1::SafetyMode mode = s.mode();
  const bool has_cbf = s.filter_case() == v1::Safety::kCbfQp;
  const bool has_q = s.filter_case() == v1::Safety::kQFilter;
  if (has_cbf && mode != v1::SAFETY_MODE_CBF_QP) {
    c->Add("safety.cbf_qp", "is set but safety.mode is not cbf_qp");
  }
  if (has_q && mode != v1::SAFETY_MODE_Q_FILTER) {
    c->Add("safety.q_filter", "is set but safety.mode is not q_filter");
  }
  if (mode == v1::SAFETY_MODE_CBF_QP && !env.key.empty() && env.key != "multi_agent") {
    c->Add("safety.mode", absl::StrCat("cbf_qp needs the multi_agent environment, not ", env.key));
  }
  if (mode != v1::SAFETY_MODE_Q_FILTER) return;
  if (!has_q) {
    c->Add("safety.q_filter", "required with mode q_filter (it names the safety agent)");
    return;
  }
  const v1::QFilter& q = s.q_filter();
  const std::string p = "safety.q_filter";
  if (q.agent() == v1::SAFETY_AGENT_KIND_UNSPECIFIED) {
    c->Add(Path(p, "agent"), "required: the safety agent, sac or dqn");
    return;
  }
  const bool sac = q.agent() == v1::SAFETY_AGENT_KIND_SAC;
  if (q.hyperparameters_case() == v1::QFilter::kSac && !sac) {
    c->Add(Path(p, "sac"), "hyperparameters for sac but agent is dqn");
  }
  if (q.hyperparameters_case() == v1::QFilter::kDqn && sac) {
    c->Add(Path(p, "dqn"), "hyperparameters for dqn but agent is sac");
  }
  if (!env.key.empty()) {
    if (sac && env.discrete_actions) {
      c->Add(Path(p, "agent"), absl::StrCat("sac needs continuous actions; environment ", env.key,
                                           " has discrete actions: use dqn"));
    }
    if (!sac && !env.discrete_actions) {
      c->Add(Path(p, "agent"), absl::StrCat("dqn needs discrete actions; environment ", env.key,
                                           " has continuous actions: use sac"));
    }
  }
  const double gamma = q.has_gamma() ? q.gamma() : 0.99;
  if (sac && q.sac().has_gamma() && q.sac().gamma() != gamma) {
    c->Add(Path(p, "sac.gamma"),
           absl::StrCat("must equal safety.q_filter.gamma (", gamma,
                        "): eq. 3.3 and the safety agent share one discount; set only that"));
  }
  if (!sac && q.dqn().has_gamma() && q.dqn().gamma() != gamma) {
    c->Add(Path(p, "dqn.gamma"),
           absl::StrCat("must equal safety.q_filter.gamma (", gamma,
                        "): eq. 3.3 and the safety agent share one discount; set only that"));
  }
  if (q.has_horizon() && env.max_steps > 0 && q.horizon() != env.max_steps) {
    c->Add(Path(p, "horizon"),
           absl::StrCat("must equal the environment's max_steps (", env.max_steps,
                        "): T of eq. 3.3 is the episode length"));
  }
  if (sac) {
    const double lo = q.sac().has_log_std_min() ? q.sac().log_std_min() : -20.0;
    const double hi = q.sac().has_log_std_max() ? q.sac().log_std_max() : 2.0;
    if (!(lo < hi)) {
      c->Add(Either(q.sac().has_log_std_max(), Path(p, "sac.log_std_min"), Path(p, "sac.log_std_max")),
             absl::StrCat("log_std_min (", lo, ") must be < log_std_max (", hi, ")"));
    }
  }
  // (eps2.fixed finiteness: the generic pass.)
  if (!run_backstop || c->count() != before) return;
  const absl::Status st = sac ? ToSafetySacOptions(q, 0).status() : ToSafetyDqnOptions(q, 0).status();
  if (!st.ok()) c->Add(Path(p, sac ? "sac" : "dqn"), std::string(st.message()));
  if (absl::Status r = ToSafetyRewardOptions(q, spec.environment()).status(); !r.ok()) {
    c->Add(p, std::string(r.message()));
  }
  if (absl::Status r = ToEps2Setting(q.eps2(), spec.environment(), 0).status(); !r.ok()) {
    c->Add(Path(p, "eps2"), std::string(r.message()));
  }
}

void CheckBudget(const v1::ExperimentSpec& spec, const EnvFacts& env, Checker* c) {
  const v1::Budget& b = spec.budget();
  if (b.has_total_steps() && b.stages_size() > 0) {
    c->Add("budget.total_steps", "set either total_steps or stages, not both");
  }
  for (int i = 0; i < b.stages_size(); ++i) {
    const v1::CurriculumStage& s = b.stages(i);
    const std::string p = absl::StrCat("budget.stages[", i, "]");
    if (env.key != "multi_agent" && !env.key.empty()) {
      if (s.has_lambda_progress()) {
        c->Add(Path(p, "lambda_progress"), "applies to the multi_agent environment only");
      }
      if (s.has_use_safety_rewards()) {
        c->Add(Path(p, "use_safety_rewards"), "applies to the multi_agent environment only");
      }
    }
  }
}

}  // namespace

std::vector<SpecIssue> CheckSpec(const v1::ExperimentSpec& spec) {
  std::vector<SpecIssue> issues;
  Checker c(&issues);
  if (!ValidName(spec.name())) {
    c.Add("name", spec.name().empty() ? "required: 1..128 of [A-Za-z0-9_.-]"
                                      : "must be 1..128 of [A-Za-z0-9_.-]");
  }
  {
    std::set<uint64_t> seen;
    for (int i = 0; i < spec.seeds_size(); ++i) {
      if (!seen.insert(spec.seeds(i)).second) {
        c.Add(absl::StrCat("seeds[", i, "]"), absl::StrCat("duplicate seed ", spec.seeds(i)));
      }
    }
  }
  c.Ranges(spec, "");
  const size_t generic = issues.size();
  // Cross-field rules; the libraries' own checks run only where the
  // generic pass found nothing (their messages would repeat it).
  if (generic == 0) {
    CheckEnvironment(spec, &c);
  } else if (!spec.environment().has_double_integrator() && !spec.environment().has_dubins_car() &&
             !spec.environment().has_soft_limb() && !spec.environment().has_multi_agent()) {
    c.Add("environment", "choose one of double_integrator, dubins_car, soft_limb, multi_agent");
  }
  const EnvFacts env = DescribeEnvironment(spec.environment());
  CheckAlgorithm(spec, env, generic == 0, &c);
  CheckSafety(spec, env, generic == 0, &c);
  CheckBudget(spec, env, &c);
  if (spec.sweep().eps2_size() > 0 && spec.safety().mode() != v1::SAFETY_MODE_Q_FILTER) {
    c.Add("sweep.eps2", "an eps2 sweep needs safety.mode q_filter");
  }
  if (spec.evaluation().wrap_size() > 0) {
    if (spec.safety().mode() != v1::SAFETY_MODE_Q_FILTER || !spec.environment().has_dubins_car()) {
      c.Add("evaluation.wrap",
            "wrapped policies (Table 3.2) need safety.mode q_filter on environment.dubins_car");
    }
    for (int i = 0; i < spec.evaluation().wrap_size(); ++i) {
      const v1::AlgorithmKind k = spec.evaluation().wrap(i).kind();
      if (k != v1::ALGORITHM_KIND_PPO && k != v1::ALGORITHM_KIND_DDPG &&
          k != v1::ALGORITHM_KIND_TD3 && k != v1::ALGORITHM_KIND_SAC &&
          k != v1::ALGORITHM_KIND_RANDOM) {
        c.Add(absl::StrCat("evaluation.wrap[", i, "].kind"),
              "must be one of ppo, ddpg, td3, sac, random");
      }
    }
  }
  // Variants: each override must apply and the varied spec must be valid.
  if (issues.empty()) {
    for (const auto& [name, variant] : spec.variants()) {
      v1::ExperimentSpec varied = spec;
      varied.clear_variants();
      const std::string vpath = absl::StrCat("variants[", name, "]");
      bool applied = true;
      for (int i = 0; i < variant.set_size(); ++i) {
        const std::string spath = absl::StrCat(vpath, ".set[", i, "]");
        auto kv = ParseOverride(variant.set(i));
        absl::Status st = kv.ok() ? ApplyOverride(&varied, kv->first, kv->second) : kv.status();
        if (!st.ok()) {
          c.Add(spath, std::string(st.message()));
          applied = false;
          break;
        }
      }
      if (!applied) continue;
      for (const SpecIssue& issue : CheckSpec(varied)) {
        c.Add(vpath, absl::StrCat("the varied spec is invalid: ", issue.path, ": ", issue.message));
      }
    }
  }
  return issues;
}

absl::Status ValidateSpec(const v1::ExperimentSpec& spec) {
  std::vector<SpecIssue> issues = CheckSpec(spec);
  if (issues.empty()) return absl::OkStatus();
  std::vector<std::string> lines;
  for (const SpecIssue& issue : issues) {
    lines.push_back(issue.path.empty() ? issue.message : absl::StrCat(issue.path, ": ", issue.message));
  }
  return absl::InvalidArgumentError(absl::StrJoin(lines, "\n"));
}

}  // namespace cosafe::experiment
