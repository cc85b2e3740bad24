// cosafe: the command-line client (../shared/DESIGN.md, "cosafe CLI").
//
//   cosafe run FILE.yaml [--db PATH] [--set key=value ...] [--variant NAME]
//              [--quiet] [--no-report] [--report-dir DIR]
//   cosafe runs [--db PATH | --server HOST:PORT] [--experiment NAME] [--status S] [--limit N]
//   cosafe show RUN [--db PATH | --server HOST:PORT]
//   cosafe metrics RUN [--key K ...] [--csv] [--db PATH | --server HOST:PORT]
//   cosafe compare RUN RUN... [--key K ...] [--db PATH | --server HOST:PORT]
//   cosafe report RUN -o DIR [--db PATH | --server HOST:PORT]
//   cosafe report --chapter 2|3 -o DIR [--db PATH | --server HOST:PORT]
//
// This file only parses and dispatches: the query commands live in
// query_commands.{h,cc}, `run` in run_command.{h,cc}, `report` in
// report_command.{h,cc} (--chapter 2: chapter2_report.{h,cc}, --chapter 3:
// chapter3_report.{h,cc}). Query
// commands open the database read-only and never create it, or, with
// --server, read a remote metrics store (cosafe-metrics-store) through
// the same MetricsReader, so the output is the same. Errors go to stderr
// as "cosafe: error: ..."; the exit code is 2 for a usage error (bad
// arguments or experiment file), 1 for a runtime error, 0 on success.
#include <cstdio>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include "CLI/CLI.hpp"
#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "clients/cli/chapter2_report.h"
#include "clients/cli/chapter3_report.h"
#include "clients/cli/query_commands.h"
#include "clients/cli/remote_commands.h"
#include "clients/cli/report_command.h"
#include "clients/cli/run_command.h"
#include "libs/core/logging.h"
#include "libs/core/status.h"
#include "services/common/grpc_security.h"

#ifndef COSAFE_VERSION
#define COSAFE_VERSION "unknown"
#endif

namespace cosafe::cli {
namespace {

constexpr int kExitUsage = 2;
constexpr int kExitRuntime = 1;
constexpr const char* kDefaultDb = "runs/cosafe.db";

void PrintError(absl::string_view message) {
  std::cerr << "cosafe: error: " << message << "\n";
  std::cerr.flush();
}

// InvalidArgument is something the user typed (exit 2); the rest happened
// while working (exit 1).
int ExitCodeFor(const absl::Status& status) {
  if (status.ok()) return 0;
  PrintError(status.message());
  return absl::IsInvalidArgument(status) ? kExitUsage : kExitRuntime;
}

// Where a query command reads: the database (read-only) or, when `server`
// is set, the metrics store serving there; runs `command` on it.
template <typename Command>
int Query(const std::string& db_path, const std::string& server, Command command) {
  if (!server.empty()) {
    auto reader = OpenServerForQuery(server);
    if (!reader.ok()) return ExitCodeFor(reader.status());
    return ExitCodeFor(command(**reader));
  }
  auto store = OpenStoreForQuery(db_path);
  if (!store.ok()) return ExitCodeFor(store.status());
  services::StoreMetricsReader reader(store->get());
  return ExitCodeFor(command(reader));
}

// --db or --server, and the TLS flags of --server (grpc_security.h:
// --tls-ca, --tls-server-name, --tls-cert, --tls-key, --token-file).
void AddSourceOptions(CLI::App* app, std::string* db, std::string* server,
                      services::GrpcClientSecurityOptions* security) {
  CLI::Option* db_option =
      app->add_option("--db", *db, "SQLite metrics database")->capture_default_str();
  app->add_option("--server", *server,
                  "Read a remote metrics store (cosafe-metrics-store) at HOST:PORT instead")
      ->excludes(db_option);
  services::AddGrpcClientSecurityFlags(app, security, /*identity_flags=*/true);
}

int Main(int argc, char** argv) {
  CLI::App app{
      "cosafe: co-safe multi-agent RL and the Q-learning safety filter: run experiments, "
      "query and compare their results",
      "cosafe"};
  app.set_version_flag("--version", std::string("cosafe ") + COSAFE_VERSION);
  app.require_subcommand(1);
  std::string log_level = "info";
  app.add_option("--log-level", log_level,
                 "Log level on stderr: trace, debug, info, warn, error, critical, off")
      ->capture_default_str();

  RunCommandArgs run_args;
  bool no_report = false;
  CLI::App* run = app.add_subcommand("run", "Run an experiment file in one process");
  run->add_option("FILE", run_args.experiment_file, "Experiment YAML (see examples/)")
      ->required();
  run->add_option("--db", run_args.db_path, "SQLite metrics database (created if absent)")
      ->capture_default_str();
  run->add_option("--set", run_args.overrides,
                  "Override one field: key=value (e.g. budget.total_steps=60000); repeatable")
      ->allow_extra_args(false);
  run->add_option("--variant", run_args.variant, "Apply a variant of the file first");
  run->add_flag("--quiet,-q", run_args.quiet, "No progress bar");
  run->add_flag("--no-report", no_report, "Do not write the HTML report");
  run->add_option("--report-dir", run_args.report_dir,
                  "Where the report goes (default: output.report_dir or runs/<run id>/report)");

  std::string db = kDefaultDb;
  std::string server;  // --server of the query commands; "" = --db
  services::GrpcClientSecurityOptions client_security;  // TLS of every --server call
  RunsArgs runs_args;
  CLI::App* runs = app.add_subcommand("runs", "List runs, newest first");
  AddSourceOptions(runs, &db, &server, &client_security);
  runs->add_option("--experiment,-e", runs_args.experiment, "Only this experiment");
  runs->add_option("--status,-s", runs_args.status,
                   "Only this status: RUNNING, FINISHED, FAILED or CANCELLED");
  runs->add_option("--limit,-n", runs_args.limit, "At most N runs (0 = all)")
      ->check(CLI::NonNegativeNumber);

  ShowArgs show_args;
  CLI::App* show = app.add_subcommand("show", "One run: record, params, metrics, episodes");
  show->add_option("RUN", show_args.run, "Run id or a unique prefix (>= 6 characters)")
      ->required();
  AddSourceOptions(show, &db, &server, &client_security);

  MetricsArgs metrics_args;
  CLI::App* metrics = app.add_subcommand("metrics", "A run's metric series");
  metrics->add_option("RUN", metrics_args.run, "Run id or a unique prefix (>= 6 characters)")
      ->required();
  metrics->add_option("--key,-k", metrics_args.keys, "Only this key (repeatable)")
      ->allow_extra_args(false);
  metrics->add_flag("--csv", metrics_args.csv, "CSV on stdout: key,step,timestamp_ms,value");
  AddSourceOptions(metrics, &db, &server, &client_security);

  CompareArgs compare_args;
  CLI::App* compare = app.add_subcommand("compare", "Runs side by side");
  compare->add_option("RUN", compare_args.runs, "Two or more run ids or unique prefixes")
      ->required()
      ->expected(2, -1);
  compare->add_option("--key,-k", compare_args.keys,
                      "Only this metric key (repeatable; default: keys every run has)")
      ->allow_extra_args(false);
  AddSourceOptions(compare, &db, &server, &client_security);

  SubmitArgs submit_args;
  CLI::App* submit = app.add_subcommand("submit", "Submit an experiment file to a learner (--server)");
  submit->add_option("FILE", submit_args.experiment_file, "Experiment YAML")->required();
  submit->add_option("--server", submit_args.server, "The learner's Experiments API, HOST:PORT")
      ->capture_default_str();
  submit->add_option("--set", submit_args.overrides, "Override one field: key=value; repeatable")
      ->allow_extra_args(false);
  submit->add_option("--variant", submit_args.variant, "Apply a variant of the file first");
  submit->add_flag("--dry-run", submit_args.validate_only,
                   "Validate on the server and create nothing");
  submit->add_flag("--watch,-w", submit_args.watch, "Follow the runs to their end");
  // --tls-ca, --tls-server-name, --tls-cert, --tls-key, --token-file of the
  // Experiments API calls (services/common/grpc_security.h).
  services::AddGrpcClientSecurityFlags(submit, &client_security, /*identity_flags=*/true);

  WatchArgs watch_args;
  CLI::App* watch = app.add_subcommand("watch", "Follow a run on a learner (--server)");
  watch->add_option("RUN", watch_args.run_id, "Run id")->required();
  watch->add_option("--server", watch_args.server, "The learner's Experiments API, HOST:PORT")
      ->capture_default_str();
  watch->add_flag("--quiet,-q", watch_args.quiet, "Only the final line");
  services::AddGrpcClientSecurityFlags(watch, &client_security, /*identity_flags=*/true);

  std::string report_run;
  std::string report_dir;
  int report_chapter = 0;  // 0 = one run's report
  CLI::App* report = app.add_subcommand(
      "report",
      "Write a run's HTML report, or with --chapter 2|3 the thesis's chapter 2 or 3 results");
  report->add_option("RUN", report_run,
                     "Run id or a unique prefix (>= 6 characters); not with --chapter");
  report->add_option("--chapter", report_chapter,
                     "Thesis chapter over every run: 2 = co-safe DTW/ToC tables, Figs. 2.6-2.10; "
                     "3 = Tables 3.1-3.2, Figs. 3.5, 3.7-3.8")
      ->check(CLI::IsMember({2, 3}));
  report->add_option("-o,--out", report_dir, "Output directory")->required();
  AddSourceOptions(report, &db, &server, &client_security);

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    if (e.get_exit_code() == 0) return app.exit(e);  // --help, --version
    const std::vector<std::string> rest = app.remaining();
    if (dynamic_cast<const CLI::RequiredError*>(&e) != nullptr && !rest.empty()) {
      PrintError(absl::StrCat("unknown command '", rest.front(),
                              "' (commands: run, submit, watch, runs, show, metrics, compare, report)"));
    } else {
      PrintError(e.what());
    }
    std::cerr << "Run 'cosafe --help' or 'cosafe <command> --help' for usage.\n";
    return kExitUsage;
  }
  if (absl::Status s = core::SetLogLevel(log_level); !s.ok()) {
    return ExitCodeFor(core::Annotate(s, "--log-level"));
  }

  if (*run) {
    run_args.report = !no_report;
    return RunCommand(run_args);
  }
  // Every --server command (submit, watch, and the queries of a remote
  // metrics store) calls with these.
  if (absl::Status s = services::SetProcessGrpcClientSecurity(client_security); !s.ok()) {
    return ExitCodeFor(s);
  }
  if (*submit) return ExitCodeFor(SubmitCommand(submit_args, std::cout));
  if (*watch) return ExitCodeFor(WatchCommand(watch_args, std::cout));
  if (*runs) {
    return Query(db, server,
                 [&](services::MetricsReader& s) { return RunsCommand(s, runs_args, std::cout); });
  }
  if (*show) {
    return Query(db, server,
                 [&](services::MetricsReader& s) { return ShowCommand(s, show_args, std::cout); });
  }
  if (*metrics) {
    return Query(db, server,
                 [&](services::MetricsReader& s) {
                   return MetricsCommand(s, metrics_args, std::cout);
                 });
  }
  if (*compare) {
    return Query(db, server,
                 [&](services::MetricsReader& s) {
                   return CompareCommand(s, compare_args, std::cout);
                 });
  }
  if (*report && report_chapter != 0) {
    if (!report_run.empty()) {
      return ExitCodeFor(absl::InvalidArgumentError(
          absl::StrCat("report: RUN ('", report_run, "') and --chapter are exclusive")));
    }
    return Query(db, server, [&](services::MetricsReader& s) -> absl::Status {
      COSAFE_ASSIGN_OR_RETURN(const std::string index,
                              report_chapter == 2 ? WriteChapter2Report(s, report_dir)
                                                  : WriteChapter3Report(s, report_dir));
      std::cout << index << "\n";
      return absl::OkStatus();
    });
  }
  if (*report) {
    if (report_run.empty()) {
      return ExitCodeFor(absl::InvalidArgumentError("report: RUN is required (or --chapter 2|3)"));
    }
    return Query(db, server, [&](services::MetricsReader& s) -> absl::Status {
      COSAFE_ASSIGN_OR_RETURN(const std::string run_id, ResolveRunId(s, report_run));
      COSAFE_ASSIGN_OR_RETURN(const std::string index, WriteRunReport(s, run_id, report_dir));
      std::cout << index << "\n";
      return absl::OkStatus();
    });
  }
  PrintError("no command given");
  return kExitUsage;
}

}  // namespace
}  // namespace cosafe::cli

int main(int argc, char** argv) { return cosafe::cli::Main(argc, argv); }
